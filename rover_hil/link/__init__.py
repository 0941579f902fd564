"""Links between the host station and the boards: messages in, messages out.

- `base`: `MessageLink` (``send(name, fields)``, ``poll(timeout)`` → frames and counted
  errors) and `Port`, the raw carrier under it.
- `serial`: `SerialLink`, COBS frames over a byte port; `open_serial` for any pyserial
  device or URL. Ports: `serial_port.SerialPort` (pyserial), `pty.PtyPort` (a new
  pseudo-terminal), `memory.memory_ports` (two ends in one process).
- `can`: `CanLink`, CAN frames over any python-can bus; `CanConfig` and `open_can`.
- `pacing`, `uart`: what a real line does that a pty or a virtual bus does not (its rate,
  and a host at the wrong baud rate), for the emulated boards.
- `faults`: seeded fault injectors around any port.

Framing lives here (and in `protocol`) only. Nothing is imported here, so that a serial
host never loads python-can.
"""
