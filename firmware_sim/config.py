"""What the emulated boards are: their configuration, in SI units.

Defaults describe the paper's test bed as this harness models it: on-board CPU boards
with PWM motor drivers, wheel encoders on the motor shafts, steering potentiometers, an
IMU and an inclinometer, and an external travel-velocity sensor forwarded by the boards.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

TIME_MODES = ("lockstep", "realtime")
DEFAULT_REALTIME_RATE_HZ = 50.0  # half of what 115200 baud allows: room for the commands


@dataclass(frozen=True)
class SensorConfig:
    """Sensor models; every noise and bias is drawn from the board's seeded generator.

    encoder_counts_per_rev: counts per *wheel* revolution: a 500-line quadrature encoder
        (×4) on the motor shaft, behind the 200:1 gearhead.
    steering_adc_bits, steering_range_rad: the potentiometer spans ±range over the ADC's
        full scale; readings are quantised to one ADC step.
    steering_adc_noise_lsb: ADC noise, 1σ, in ADC steps, before quantisation.
    accel_*, gyro_*: white noise (1σ per sample) and a constant bias per axis drawn at
        power-up (1σ given here), in body axes (x forward, y left, z up).
    incline_noise_rad: inclinometer noise, 1σ per sample.
    current_noise_A: motor current sense noise, 1σ.
    external_velocity_noise_m_s: the external travel-velocity sensor's noise, 1σ.
    """

    encoder_counts_per_rev: int = 4 * 500 * 200
    steering_adc_bits: int = 12
    steering_range_rad: float = math.radians(150.0)
    steering_adc_noise_lsb: float = 0.5
    accel_noise_m_s2: float = 0.02
    accel_bias_m_s2: float = 0.05
    gyro_noise_rad_s: float = 0.002
    gyro_bias_rad_s: float = 0.005
    incline_noise_rad: float = 0.002
    current_noise_A: float = 0.005
    external_velocity_noise_m_s: float = 0.002

    def __post_init__(self):
        if self.encoder_counts_per_rev < 1:
            raise ValueError("encoder_counts_per_rev must be at least 1")
        if not 2 <= self.steering_adc_bits <= 24:
            raise ValueError("steering_adc_bits must lie in [2, 24]")
        for name in ("steering_range_rad",):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive")
        for name in ("steering_adc_noise_lsb", "accel_noise_m_s2", "accel_bias_m_s2",
                     "gyro_noise_rad_s", "gyro_bias_rad_s", "incline_noise_rad",
                     "current_noise_A", "external_velocity_noise_m_s"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must not be negative")


@dataclass(frozen=True)
class BoardConfig:
    """The boards' behaviour.

    time_mode: ``lockstep`` (each SET_DUTY advances the plant one control period and is
        answered by one TELEMETRY; board time is simulated time) or ``realtime`` (the
        plant follows the wall clock; TELEMETRY streams at the configured rate).
    control_period_s: lockstep period when the host configures telemetry rate 0; with a
        rate r > 0 the lockstep period is 1/r.
    telemetry_rate_hz: the power-up telemetry rate (realtime: streaming; lockstep: only
        sets the period, see above); default 50 Hz in realtime, 0 in lockstep. CONFIGURE
        changes it.
    watchdog_timeout_s: power-up watchdog timeout; CONFIGURE changes it; 0 disables.
    duty_limit: |duty| is clamped to this.
    duty_slew_rate_per_s: the duty moves towards its set-point by at most this much per
        second, updated every ``pwm_update_period_s`` (soft start for the gearboxes).
    steering_limit_rad: steering set-points are clamped to ±this.
    response_time_s: on a paced link, the firmware's time from a command's last byte to
        its answer's first. The answer leaves that long after the command is in, however
        long the plant process took for it: real boards read their sensors without a
        round trip to another process.
    """

    time_mode: str = "realtime"
    control_period_s: float = 0.01
    telemetry_rate_hz: float | None = None
    watchdog_timeout_s: float = 1.0  # the host's default too (docs/resilience.md)
    duty_limit: float = 1.0
    duty_slew_rate_per_s: float = 10.0
    pwm_update_period_s: float = 0.001
    steering_limit_rad: float = math.radians(90.0)
    board_id: int = 1
    firmware_version: tuple[int, int, int] = (0, 1, 0)
    seed: int = 0
    response_time_s: float = 1e-4
    sensors: SensorConfig = field(default_factory=SensorConfig)

    def __post_init__(self):
        if self.time_mode not in TIME_MODES:
            raise ValueError(f"time mode {self.time_mode!r}: choose one of {TIME_MODES}")
        if self.telemetry_rate_hz is None:
            default = 0.0 if self.time_mode == "lockstep" else DEFAULT_REALTIME_RATE_HZ
            object.__setattr__(self, "telemetry_rate_hz", default)
        if not 0.0 < self.control_period_s <= 1.0:
            raise ValueError(f"control period {self.control_period_s} s outside (0, 1]")
        if not 0.0 <= self.telemetry_rate_hz <= 1000.0:
            raise ValueError(f"telemetry rate {self.telemetry_rate_hz} Hz outside [0, 1000]")
        if not 0.0 <= self.watchdog_timeout_s <= 65.535:
            raise ValueError(f"watchdog timeout {self.watchdog_timeout_s} s outside [0, 65.535]")
        if not 0.0 < self.duty_limit <= 1.0:
            raise ValueError(f"duty limit {self.duty_limit} outside (0, 1]")
        if not self.duty_slew_rate_per_s > 0.0:
            raise ValueError("duty slew rate must be positive")
        if not self.pwm_update_period_s > 0.0:
            raise ValueError("PWM update period must be positive")
        if not 0.0 < self.steering_limit_rad <= math.pi:
            raise ValueError("steering limit must lie in (0, π]")
        if self.seed < 0:
            raise ValueError("seed must not be negative")
        if not 0.0 <= self.response_time_s <= 1.0:
            raise ValueError(f"response time {self.response_time_s} s outside [0, 1]")
