"""The emulated on-board CPU boards: command handling, time modes, watchdog, telemetry.

The boards handle messages; their link (`rover_hil.link`) owns the framing. What the
firmware does with each intact message (bad frames are counted by the link and skipped,
never answered, see protocol/SPEC.md):

- IDENTIFY_REQUEST → IDENTIFY_RESPONSE; HEARTBEAT → HEARTBEAT with the board's time.
- CONFIGURE → ACK, or NACK BAD_VALUE for a telemetry rate the paced wire cannot carry.
  It sets the telemetry rate and watchdog timeout and clears a latched watchdog fault:
  a host that (re)connects says so by configuring.
- SET_DUTY → duties clamped to ±``duty_limit`` and slewed (see `DutyOutput`), steering
  set-points clamped to ±``steering_limit_rad``; feeds the watchdog. NACK BAD_STATE while
  a watchdog fault is latched.
- A frame with a good CRC but a wrong version, unknown type or wrong length (the link
  reports it with its type and seq) → NACK BAD_VERSION / UNKNOWN_TYPE / BAD_LENGTH; a
  board → host message → NACK BAD_STATE.

Time modes (the bytes on the wire are the same in both):

- **lockstep**: every SET_DUTY advances the plant one control period (1 / telemetry
  rate, or ``control_period_s`` when the rate is 0), in one plant request that carries
  the period's PWM duty segments, and is answered by one TELEMETRY whose ``cycle``
  echoes it. The same SET_DUTY again (a host's resend: same cycle, same duties) is
  answered with the same TELEMETRY and advances nothing, so a lost or late reply costs
  the run no period. Board time is simulated time: nothing moves between
  commands, and a run is reproducible bit for bit with the same seed.
- **realtime**: the plant follows the wall clock, caught up to "now" whenever the board
  looks at it (a command, a telemetry instant, a watchdog trip, and at least every
  ``SYNC_PERIOD_S``), with each duty held exactly over the simulated time it applied.
  TELEMETRY streams at the configured rate; with rate 0 each SET_DUTY is answered by
  one TELEMETRY sampled on arrival.

The watchdog runs on wall time in both modes: a host that goes silent for longer than
the timeout gets one FAULT (WATCHDOG, all wheels) and its duties forced to 0 — in
lockstep the plant stands still meanwhile, so only the zeroed duties show.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from protocol import (
    DUTY_FIELDS,
    MESSAGES,
    PROTOCOL_VERSION,
    STEER_SETPOINT_FIELDS,
    ErrorCode,
    FaultFlags,
    Frame,
    WheelMask,
    link_budget,
)

from .actuators import DutyOutput, Watchdog, period_segments
from .config import BoardConfig
from .sensors import SensorModels
from .telemetry import telemetry_fields, wire_time

SYNC_PERIOD_S = 0.02  # realtime: longest the plant waits to be caught up with the clock
_ALL_WHEELS = int(WheelMask.FL | WheelMask.FR | WheelMask.RL | WheelMask.RR)

_NACK_FOR = {
    "version_errors": ErrorCode.BAD_VERSION,
    "unknown_type": ErrorCode.UNKNOWN_TYPE,
    "length_errors": ErrorCode.BAD_LENGTH,
}
_FROM_BOARD_ONLY = frozenset(("IDENTIFY_RESPONSE", "TELEMETRY", "FAULT"))


@dataclass
class BoardCounters:
    """What the firmware did; what its link received and discarded, the link counts."""

    frames_rx: int = 0
    frames_tx: int = 0
    rejected_rx: int = 0  # intact frames the link could not decode, each NACKed
    set_duty_rx: int = 0
    set_duty_repeats: int = 0  # lockstep: the same command again, answered as before
    telemetry_tx: int = 0
    nacks_tx: int = 0
    acks_tx: int = 0
    faults_tx: int = 0
    watchdog_trips: int = 0
    telemetry_late: int = 0
    host_acks_rx: int = 0
    host_nacks_rx: int = 0

    def as_dict(self) -> dict[str, int]:
        return asdict(self)


class Board:
    """One emulated board set on a `rover_hil.link.base.MessageLink` (``link``), in front
    of a plant (`firmware_sim.plant_link.PlantLink` or anything with its ``step`` and
    ``sample``). The caller hands what the link received to `receive` and calls `poll`
    by `next_deadline`."""

    def __init__(self, config: BoardConfig, plant, link, now: float, *,
                 max_telemetry_rate_hz: float | None = None, faults=None):
        self.config = config
        self.plant = plant
        self.link = link
        self.lockstep = config.time_mode == "lockstep"
        self.sensors = SensorModels(config.sensors, config.seed)
        self.output = DutyOutput(config.duty_limit, config.duty_slew_rate_per_s,
                                 config.pwm_update_period_s)
        self.watchdog = Watchdog(config.watchdog_timeout_s)
        self.counters = BoardCounters()
        self.steer_setpoint = [0.0] * 4
        self.last_cycle = 0
        # Lockstep: the last SET_DUTY handled and the TELEMETRY that answered it.
        self._answered: tuple[dict, dict] | None = None
        self.max_telemetry_rate_hz = max_telemetry_rate_hz
        self.dt_s = float(plant.dt_s)
        self._pwm_steps = max(1, round(config.pwm_update_period_s / self.dt_s))
        self._steps = 0
        self._epoch = now
        self._reply_at: float | None = None  # while a received message is handled
        self._set_rate(config.telemetry_rate_hz, now)
        self._next_sync = now + SYNC_PERIOD_S
        # Injected faults (`firmware_sim.faults.BoardFaults`), and whether lockstep follows
        # the wall clock meanwhile (a fault cut the host off: see `follow_clock`).
        self.faults = faults or None
        self._free_running = False
        if self.faults is not None:
            self.faults.attach(self)

    # ---- configuration -------------------------------------------------------------------

    def _set_rate(self, rate_hz: float, now: float) -> None:
        self.telemetry_rate_hz = rate_hz
        period = 1.0 / rate_hz if rate_hz > 0 else self.config.control_period_s
        # Lockstep periods are whole plant steps (a 30 Hz rate gives 33 ms periods).
        self.steps_per_period = max(1, round(period / self.dt_s))
        self._telemetry_period_s = 1.0 / rate_hz if rate_hz > 0 else math.inf
        self._next_telemetry = (now + self._telemetry_period_s
                                if rate_hz > 0 and not self.lockstep else math.inf)

    @property
    def time_s(self) -> float:
        """Board time: the plant's simulated time (= wall time since boot in realtime)."""
        return self.plant.sample.time_s

    # ---- messages in ---------------------------------------------------------------------

    def receive(self, item, arrived_at: float) -> None:
        """One thing the link received at ``arrived_at``: a message, or a frame it could not
        decode. An answer leaves ``response_time_s`` after its command arrived (a paced
        link holds it until then)."""
        if self.faults is not None and self.faults.before_receive(item, arrived_at):
            return  # a board that stopped answering
        self._reply_at = arrived_at + self.config.response_time_s
        try:
            if type(item) is Frame:
                self.handle(item, arrived_at)
            else:
                self._rejected(item)
        finally:
            self._reply_at = None

    def _rejected(self, error) -> None:
        """A frame the link could not decode: NACKed when its CRC passed (its header says
        what it was), else only counted by the link."""
        code = _NACK_FOR.get(error.counter)
        if code is not None and error.type_id is not None:
            self.counters.rejected_rx += 1
            self._nack(error.seq, error.type_id, code)

    def handle(self, frame, now: float) -> None:
        """One intact message from the host."""
        counters = self.counters
        counters.frames_rx += 1
        kind = frame.msg_type
        if kind == "SET_DUTY":
            self._set_duty(frame, now)
        elif kind == "IDENTIFY_REQUEST":
            major, minor, patch = self.config.firmware_version
            self._send("IDENTIFY_RESPONSE", {
                "board_id": self.config.board_id, "firmware_major": major,
                "firmware_minor": minor, "firmware_patch": patch,
                "protocol_version": PROTOCOL_VERSION})
        elif kind == "CONFIGURE":
            self._configure(frame, now)
        elif kind == "HEARTBEAT":
            if not self.lockstep:
                self._sync(now)
            self._send("HEARTBEAT", {"time_s": wire_time(self.time_s)})
        elif kind == "ACK":
            counters.host_acks_rx += 1
        elif kind == "NACK":
            counters.host_nacks_rx += 1
        elif kind in _FROM_BOARD_ONLY:
            self._nack(frame.seq, MESSAGES[kind].type_id, ErrorCode.BAD_STATE)
        else:  # a message type added to the protocol but not to this firmware
            self._nack(frame.seq, MESSAGES[kind].type_id, ErrorCode.UNKNOWN_TYPE)

    # ---- commands ------------------------------------------------------------------------

    def _configure(self, frame, now: float) -> None:
        rate = float(frame.fields["telemetry_rate_hz"])
        limit = self.max_telemetry_rate_hz
        if not self.lockstep and rate > 0 and limit is not None and rate > limit:
            self._nack(frame.seq, MESSAGES["CONFIGURE"].type_id, ErrorCode.BAD_VALUE)
            return
        if not self.lockstep:
            self._sync(now)
        self._answered = None  # a new host: its first command is a new one
        self._set_rate(rate, now)
        self.watchdog.clear(float(frame.fields["watchdog_timeout_s"]))
        self.counters.acks_tx += 1
        self._send("ACK", {"acked_seq": frame.seq, "acked_type_id": MESSAGES["CONFIGURE"].type_id})

    def _set_duty(self, frame, now: float) -> None:
        fields = frame.fields
        self.counters.set_duty_rx += 1
        if self.watchdog.latched or (self.faults is not None and self.faults.refuses_commands):
            self._nack(frame.seq, MESSAGES["SET_DUTY"].type_id, ErrorCode.BAD_STATE)
            return
        self.watchdog.feed(now)
        if self.lockstep and self._answered is not None and self._answered[0] == fields:
            # The host sent the same command again, cycle number and all: its reply was
            # lost or late. The same answer again, and the plant stays where it was.
            self.counters.set_duty_repeats += 1
            self._send_telemetry(self._answered[1])
            return
        if not self.lockstep:
            self._sync(now)  # the previous duties held until this very moment
        limit = self.config.steering_limit_rad
        self.output.set_target([fields[name] for name in DUTY_FIELDS])
        self.steer_setpoint = [min(limit, max(-limit, fields[name])) for name in STEER_SETPOINT_FIELDS]
        self.last_cycle = fields["cycle"]
        if self.lockstep:
            self._advance(self.steps_per_period)
            self._answered = (dict(fields), self._send_telemetry())
        elif self.telemetry_rate_hz == 0:
            self._send_telemetry()

    # ---- time ----------------------------------------------------------------------------

    def _advance(self, n_steps: int) -> None:
        """Run the plant ``n_steps`` in one request: the duties the output holds, updated
        every ``pwm_update_period_s`` while they slew, as (steps, duties) segments."""
        segments, self._steps = period_segments(self.output, self._steps, n_steps, self._pwm_steps)
        if segments:
            self.plant.step(segments, self.steer_setpoint)

    def _sync(self, now: float) -> None:
        due = int((now - self._epoch) / self.dt_s + 1e-9)
        if due > self._steps:
            self._advance(due - self._steps)

    def poll(self, now: float) -> None:
        """Timers: watchdog, and in realtime telemetry streaming and clock catch-up."""
        if self.faults is not None:
            self.faults.update(now)
        if self.watchdog.expired(now):
            self._trip_watchdog(now)
        if self.lockstep and not self._free_running:
            return
        if now >= self._next_telemetry:
            self._sync(now)
            self._send_telemetry()
            self._next_telemetry += self._telemetry_period_s
            if self._next_telemetry <= now:  # fell behind (a stalled process): skip, count
                self.counters.telemetry_late += 1
                self._next_telemetry = now + self._telemetry_period_s
        if now >= self._next_sync:
            self._sync(now)
            self._next_sync = now + SYNC_PERIOD_S

    def next_deadline(self) -> float:
        if self.lockstep and not self._free_running:
            return self.watchdog.deadline
        return min(self.watchdog.deadline, self._next_telemetry, self._next_sync)

    def _trip_watchdog(self, now: float) -> None:
        if not self.lockstep or self._free_running:
            self._sync(now)
        self.counters.watchdog_trips += 1
        self.report_fault(FaultFlags.WATCHDOG)

    def report_fault(self, flags: FaultFlags) -> None:
        """Duties to 0, latched as a watchdog trip is (SET_DUTY NACKed BAD_STATE until a
        CONFIGURE), and one FAULT for all wheels. DRIVER_FAULT: the plant (the drivers and
        sensors) stopped answering (`firmware_sim.plant_link`)."""
        self.output.force_zero()
        self.watchdog.trip()
        self.counters.faults_tx += 1
        self._send("FAULT", {"time_s": wire_time(self.time_s), "cycle": self.last_cycle,
                             "fault_flags": int(flags), "wheel_mask": _ALL_WHEELS})

    # ---- injected faults -----------------------------------------------------------------

    def reboot(self, now: float) -> None:
        """A reset (the ``board_reset`` fault), on the same plant and link: outputs off,
        set-points and cycle forgotten, the power-up telemetry rate and watchdog timeout,
        the watchdog armed at once, the sequence numbers from 0. (The board's clock is the
        plant's and goes on.)"""
        self.output.force_zero()
        self.steer_setpoint = [0.0] * 4
        self.last_cycle = 0
        self._answered = None
        self._set_rate(self.config.telemetry_rate_hz, now)
        self.watchdog.clear(self.config.watchdog_timeout_s)
        self.watchdog.feed(now)
        self.link.restart_sequence()

    def follow_clock(self, now: float | None) -> None:
        """Lockstep: from ``now`` on the plant follows the wall clock, as in realtime, while
        a fault leaves the host no way to command the boards; None: lockstep again."""
        self._free_running = now is not None
        self._answered = None  # the plant moves on without commands: an old answer is stale
        if now is not None:
            self._epoch = now - self._steps * self.dt_s
            self._next_sync = now + SYNC_PERIOD_S

    # ---- messages out --------------------------------------------------------------------

    def _send(self, name: str, fields: dict) -> None:
        if self.faults is not None and self.faults.silent:
            return
        self.link.send(name, fields, at=self._reply_at, quantised=False)
        self.counters.frames_tx += 1

    def _nack(self, seq: int, type_id: int, code: ErrorCode) -> None:
        self.counters.nacks_tx += 1
        self._send("NACK", {"rejected_seq": seq, "rejected_type_id": type_id,
                            "error_code": int(code)})

    def _send_telemetry(self, fields: dict | None = None) -> dict:
        """Sends ``fields`` (default: a new sample) as TELEMETRY; returns them."""
        fields = self.telemetry_fields() if fields is None else fields
        self.counters.telemetry_tx += 1
        self._send("TELEMETRY", fields)
        return fields

    def telemetry_fields(self) -> dict[str, float | int]:
        sample = self.plant.sample
        return telemetry_fields(self.sensors.sample(sample), sample.current_limited,
                                self.last_cycle, self.watchdog.latched)


def wire_telemetry_limit_hz(baud: int) -> float:
    """Highest streaming telemetry rate a paced line at ``baud`` can carry."""
    return link_budget(baud).full_duplex_exchanges_per_s
