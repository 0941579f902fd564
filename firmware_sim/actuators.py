"""The motor-driver side of the boards: duty clamp, slew limit, watchdog; and a PWM driver
stuck at a duty (the injected fault ``pwm_stuck``, `rover_hil.fault_catalog`), which
nothing the firmware does moves, the watchdog's forced zero included."""

from __future__ import annotations

import math


class DutyOutput:
    """Four PWM duties: set-points clamped to ±limit, the applied duty slewing towards
    them by at most ``slew_rate_per_s × update_period_s`` per PWM update. Plain lists: at
    four values they cost a fraction of numpy's per-call overhead, once per cycle."""

    def __init__(self, limit: float, slew_rate_per_s: float, update_period_s: float):
        self.limit = float(limit)
        self.max_step = float(slew_rate_per_s) * float(update_period_s)
        self.target = [0.0] * 4
        self.applied = [0.0] * 4
        self.settled = True
        self.stuck: dict[int, float] = {}  # wheel → the duty its driver is stuck at

    def set_target(self, duties) -> None:
        limit = self.limit
        self.target = [min(limit, max(-limit, float(d))) for d in duties]
        self._settle()

    def update(self) -> None:
        """One PWM update."""
        if self.settled:
            return
        step = self.max_step
        self.applied = [a + min(step, max(-step, t - a))
                        for a, t in zip(self.applied, self.target, strict=True)]
        self._settle()

    def force_zero(self) -> None:
        """Watchdog: outputs off at once, set-points forgotten (no slew on the way down)."""
        self.target = [0.0] * 4
        self.applied = [0.0] * 4
        self._settle()

    def stick(self, wheel: int, duty: float | None) -> None:
        """The driver of ``wheel`` stuck at ``duty`` from now on (None: free again, slewing
        from there to its set-point)."""
        if duty is None:
            self.stuck.pop(wheel, None)
        else:
            self.stuck[wheel] = float(duty)
        self._settle()

    def _settle(self) -> None:
        if self.stuck:
            stuck = self.stuck
            self.applied = [stuck.get(w, a) for w, a in enumerate(self.applied)]
            self.settled = all(t == a for w, (t, a) in enumerate(zip(self.target, self.applied, strict=True))
                               if w not in self.stuck)
        else:
            self.settled = self.target == self.applied


def period_segments(output: DutyOutput, steps: int, n_steps: int, pwm_steps: int):
    """The duties ``output`` holds over the next ``n_steps`` plant steps, from step count
    ``steps`` on, updated every ``pwm_steps`` steps while they slew: (segments, new step
    count), segments as (steps, duties). The boards send these to the plant; a run log's
    replay computes the same."""
    segments = []
    while n_steps > 0:
        phase = steps % pwm_steps
        if phase == 0:
            output.update()
        if output.settled:
            segments.append((n_steps, output.applied))
            steps += n_steps
            break
        k = min(n_steps, pwm_steps - phase)
        segments.append((k, output.applied))
        steps += k
        n_steps -= k
    return segments, steps


class Watchdog:
    """Trips when no valid SET_DUTY came for ``timeout_s`` of wall time, then latches.

    It is armed by the first SET_DUTY (a board nobody has commanded yet has nothing to
    stop) and disarmed and cleared by CONFIGURE, which is how a host that reconnects
    says it is in charge again. A timeout of 0 disables it.
    """

    def __init__(self, timeout_s: float):
        self.timeout_s = float(timeout_s)
        self.armed = False
        self.latched = False
        self.last_feed = -math.inf

    def feed(self, now: float) -> None:
        self.armed = True
        self.last_feed = now

    def clear(self, timeout_s: float | None = None) -> None:
        if timeout_s is not None:
            self.timeout_s = float(timeout_s)
        self.armed = False
        self.latched = False

    @property
    def deadline(self) -> float:
        if not self.armed or self.latched or self.timeout_s <= 0.0:
            return math.inf
        return self.last_feed + self.timeout_s

    def expired(self, now: float) -> bool:
        return now >= self.deadline

    def trip(self) -> None:
        self.latched = True
