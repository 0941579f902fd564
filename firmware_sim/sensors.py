"""Sensor models of the boards: what the plant's physics looks like through real sensors.

The plant process reports sensor-level truth (wheel rotation angles, steering angles,
motor currents, the body's specific force and angular rate, its attitude, the true
travel velocity); these models turn one such sample into what the boards put in a
TELEMETRY frame:

- encoders: integer counts, ``floor(angle · counts_per_rev / 2π)``; the wheel speed is
  the count difference over the time since the previous sample, as a board computes it;
- steering potentiometers: ADC noise, then quantisation to the ADC's step;
- IMU: accelerometer and rate gyro with a per-axis bias drawn at power-up and white
  noise per sample; the inclinometer reads attitude plus white noise;
- current sense and the external travel-velocity sensor: white noise.

All randomness comes from one ``numpy.random.Generator`` seeded at power-up, drawn in a
fixed order per sample, so a run with a seed is reproducible bit for bit.

Injected sensor faults (`rover_hil.fault_catalog`, layer ``sensor``) act here, on what
the boards read (`SensorFaults`): an encoder that drops pulses or sticks, an IMU bias
step, a stuck inclinometer, a lost external velocity sensor. Their random draws (encoder
dropout) come from a generator of their own, so that the noise above is the same with
and without them.
"""

from __future__ import annotations

import math

import numpy as np

from .config import SensorConfig

TWO_PI = 2.0 * math.pi
# One standard-normal draw per sample, used in this order: steering 4, accel 3, gyro 3,
# inclinometer 2, current 4, external velocity 1.
_NOISE_SIZE = 17


class SensorFaults:
    """The sensor faults now on; each is switched by `start` and `stop` with the catalog's
    kind and values (``wheels``: indices in the wire's wheel order)."""

    def __init__(self, seed):
        self.rng = np.random.default_rng(seed)
        self.stuck: dict[int, int] = {}  # wheel → the count it reads
        self.dropout: dict[int, float] = {}  # wheel → probability per sample
        self.lost_counts = [0] * 4  # pulses lost so far, per wheel
        self.accel_step = [0.0] * 3
        self.gyro_step = [0.0] * 3
        self.incline: list[float] | None = None  # the stuck reading
        self.velocity_lost = False
        self.active = False
        self._freeze_incline = False
        self._previous_true = [0] * 4
        self._last_counts = [0] * 4
        self._last_incline = [0.0, 0.0]

    def start(self, kind: str, values: dict, wheels=()) -> None:
        if kind == "encoder_stuck":
            for w in wheels:
                self.stuck[w] = self._last_counts[w]
        elif kind == "encoder_dropout":
            for w in wheels:
                self.dropout[w] = values["rate"]
        elif kind == "imu_bias_step":
            axis = "xyz".index(values["axis"])
            self.accel_step[axis] += values["accel_m_s2"]
            self.gyro_step[axis] += values["gyro_rad_s"]
        elif kind == "inclinometer_stuck":
            self.incline = list(self._last_incline)
        elif kind == "velocity_sensor_lost":
            self.velocity_lost = True
        self._update()

    def stop(self, kind: str, values: dict, wheels=()) -> None:
        if kind == "encoder_stuck":
            for w in wheels:
                self.stuck.pop(w, None)
        elif kind == "encoder_dropout":
            for w in wheels:
                self.dropout.pop(w, None)
        elif kind == "imu_bias_step":
            axis = "xyz".index(values["axis"])
            self.accel_step[axis] -= values["accel_m_s2"]
            self.gyro_step[axis] -= values["gyro_rad_s"]
        elif kind == "inclinometer_stuck":
            self.incline = None
        elif kind == "velocity_sensor_lost":
            self.velocity_lost = False
        self._update()

    def _update(self) -> None:
        self.active = bool(self.stuck or self.dropout or any(self.accel_step)
                           or any(self.gyro_step) or self.incline is not None
                           or self.velocity_lost)

    def counts(self, true_counts: list[int]) -> list[int]:
        """What the encoders read of the ``true_counts``: dropped pulses never come back."""
        lost, previous = self.lost_counts, self._previous_true
        for w, rate in self.dropout.items():
            if self.rng.random() < rate:  # this sample's pulses are lost
                lost[w] += true_counts[w] - previous[w]
        read = [c - lost_w for c, lost_w in zip(true_counts, lost, strict=True)]
        for w, frozen in self.stuck.items():
            read[w] = frozen
        return read

    def note(self, true_counts: list[int], read_counts: list[int], incline: list[float]) -> None:
        """The last sample, faults or not: what a fault that starts now freezes."""
        self._previous_true = true_counts
        self._last_counts = read_counts
        self._last_incline = incline

    def apply(self, measured: dict) -> dict:
        """``measured`` (`SensorModels.sample`) with the faults on now."""
        measured["accel_m_s2"] = [a + s for a, s in zip(measured["accel_m_s2"], self.accel_step, strict=True)]
        measured["gyro_rad_s"] = [g + s for g, s in zip(measured["gyro_rad_s"], self.gyro_step, strict=True)]
        if self.incline is not None:
            measured["incline_rad"] = list(self.incline)
        if self.velocity_lost:
            measured["velocity_m_s"] = 0.0
            measured["velocity_valid"] = False
        return measured


class SensorModels:
    """Pure Python on four-element tuples: at this size it is several times faster than
    numpy, and the control loop runs it once per cycle."""

    def __init__(self, config: SensorConfig, seed: int):
        self.config = config
        self.rng = np.random.default_rng(seed)
        # The faults' own generator: the noise sequence above is the same without them.
        self.faults = SensorFaults(np.random.SeedSequence([seed, 0x5E5]))
        self.accel_bias_m_s2 = self.rng.normal(0.0, config.accel_bias_m_s2, 3).tolist()
        self.gyro_bias_rad_s = self.rng.normal(0.0, config.gyro_bias_rad_s, 3).tolist()
        self._counts_per_rad = config.encoder_counts_per_rev / TWO_PI
        self._rad_per_count = TWO_PI / config.encoder_counts_per_rev
        self._adc_max = (1 << config.steering_adc_bits) - 1
        self._adc_step_rad = 2.0 * config.steering_range_rad / self._adc_max
        self._previous_counts: list[int] | None = None
        self._previous_time_s = 0.0
        self._omega = [0.0] * 4

    def encoder_counts(self, wheel_angle_rad) -> list[int]:
        """Unwrapped counts; the wire carries them modulo 2³²."""
        per_rad = self._counts_per_rad
        return [math.floor(angle * per_rad) for angle in wheel_angle_rad]

    def wheel_speed(self, counts: list[int], time_s: float) -> list[float]:
        """Count difference over elapsed time since the previous sample; held if none."""
        previous = self._previous_counts
        if previous is not None and time_s > self._previous_time_s:
            scale = self._rad_per_count / (time_s - self._previous_time_s)
            self._omega = [(now - before) * scale for now, before in zip(counts, previous, strict=True)]
        self._previous_counts = counts
        self._previous_time_s = time_s
        return self._omega

    def potentiometer(self, steering_rad, noise_lsb) -> list[float]:
        offset, step, top = self.config.steering_range_rad, self._adc_step_rad, self._adc_max
        return [min(top, max(0, round((angle + offset) / step + noise))) * step - offset
                for angle, noise in zip(steering_rad, noise_lsb, strict=True)]

    def sample(self, plant) -> dict[str, list | float]:
        """Measured values for one `rover_hil.plant.process.PlantSample`."""
        c = self.config
        n = self.rng.standard_normal(_NOISE_SIZE).tolist()
        true_counts = self.encoder_counts(plant.wheel_angle_rad)
        faults = self.faults
        counts = faults.counts(true_counts) if faults.active else true_counts
        time_s = plant.time_s
        accel_noise, gyro_noise = c.accel_noise_m_s2, c.gyro_noise_rad_s
        current_noise = c.current_noise_A
        measured = {
            "time_s": time_s,
            "encoder_count": counts,
            "omega_rad_s": self.wheel_speed(counts, time_s),
            "steer_rad": self.potentiometer(plant.steering_rad,
                                            [c.steering_adc_noise_lsb * x for x in n[0:4]]),
            "accel_m_s2": [f + b + accel_noise * x for f, b, x in
                           zip(plant.specific_force_m_s2, self.accel_bias_m_s2, n[4:7], strict=True)],
            "gyro_rad_s": [w + b + gyro_noise * x for w, b, x in
                           zip(plant.angular_rate_rad_s, self.gyro_bias_rad_s, n[7:10], strict=True)],
            "incline_rad": [plant.pitch_rad + c.incline_noise_rad * n[10],
                            plant.roll_rad + c.incline_noise_rad * n[11]],
            "current_A": [i + current_noise * x for i, x in zip(plant.current_A, n[12:16], strict=True)],
            "velocity_m_s": plant.velocity_m_s + c.external_velocity_noise_m_s * n[16],
        }
        if faults.active:
            faults.apply(measured)
        faults.note(true_counts, counts, measured["incline_rad"])
        return measured
