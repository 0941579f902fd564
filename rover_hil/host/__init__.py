"""The host station: the program on the host side of the link to the rover's boards.

- `station`: the handshake and the telemetry-driven control loop on a `MessageLink`.
- `recorder`: every message sent and received, every counted error, in one CSV log.
- `session`: open a link, run a station, return its summary; emulators' ready files.
- `observation`: one TELEMETRY frame as controllers and estimators see it.
- `control`, `estimation`: the controllers and the travel-velocity / slip estimators.
- `can_replay`: a recorded CAN log turned into the recorder's CSV log.
"""
