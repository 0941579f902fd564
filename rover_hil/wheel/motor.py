"""Brushed DC wheel motor behind an H-bridge PWM driver.

The driver averages the PWM: the armature sees duty·V_supply, with duty in [−1, 1].
The armature inductance is left out: for motors of this size L/R is a few tenths of a
millisecond, below the 1 ms plant step, so the current follows the voltage.

    i = clip((duty·V − k_e·G·ω) / R, ±I_max)
    T_wheel = η·G·k_t·i − T_c·tanh(ω/ω_c) − b·ω

The default values describe a 12 V, 2 A gearmotor of the kind that sits inside a
0.09 m-radius wheel on a 25 kg rover: a Maxon-class RE-25 (k_t = k_e = 0.02 N·m/A,
R = 2 Ω, rotor 10.8 g·cm²) on a 200:1 gearhead at 70 % efficiency. That gives about
5.6 N·m at the wheel at the current limit, several times what dry sand can take under a
quarter of the rover's weight (≈ 2 N·m at s = 1), so the motors can spin the wheels
— the failure the paper's traction control prevents — and a no-load wheel speed of
about 2.9 rad/s (0.26 m/s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class MotorParameters:
    supply_voltage_V: float = 12.0
    resistance_ohm: float = 2.0
    torque_constant_Nm_A: float = 0.02
    back_emf_V_s_rad: float = 0.02
    gear_ratio: float = 200.0
    gear_efficiency: float = 0.7
    current_limit_A: float = 2.0
    coulomb_friction_Nm: float = 0.05  # at the wheel
    coulomb_smoothing_rad_s: float = 0.05  # friction reaches 76 % of T_c here
    viscous_friction_Nm_s_rad: float = 0.01  # at the wheel
    rotor_inertia_kg_m2: float = 1.08e-6  # 10.8 g·cm²; ×G² it dominates the wheel's own
    wheel_inertia_kg_m2: float = 0.003  # 0.8 kg aluminium wheel with its paddles

    @property
    def inertia_at_wheel_kg_m2(self) -> float:
        return self.wheel_inertia_kg_m2 + self.gear_ratio**2 * self.rotor_inertia_kg_m2

    @property
    def torque_per_amp_at_wheel(self) -> float:
        return self.gear_efficiency * self.gear_ratio * self.torque_constant_Nm_A

    def at_current_limit(self, current_A) -> list[bool]:
        """Whether each of these currents is held at the limit (to within the rounding of
        the clip that put it there)."""
        limit = self.current_limit_A * (1 - 1e-9)
        return [abs(c) >= limit for c in current_A]

    @property
    def back_emf_damping_Nm_s_rad(self) -> float:
        """dT/dω at the wheel from back-EMF while the current is not limited."""
        return (self.torque_per_amp_at_wheel * self.back_emf_V_s_rad * self.gear_ratio
                / self.resistance_ohm)


class Motor:
    def __init__(self, parameters: MotorParameters | None = None):
        self.p = parameters or MotorParameters()

    def current_A(self, duty, omega_rad_s):
        p = self.p
        volts = np.clip(duty, -1.0, 1.0) * p.supply_voltage_V
        current = (volts - p.back_emf_V_s_rad * p.gear_ratio * np.asarray(omega_rad_s)) / p.resistance_ohm
        return np.clip(current, -p.current_limit_A, p.current_limit_A)

    def friction_Nm(self, omega_rad_s):
        p = self.p
        w = np.asarray(omega_rad_s, dtype=float)
        return (p.coulomb_friction_Nm * np.tanh(w / p.coulomb_smoothing_rad_s)
                + p.viscous_friction_Nm_s_rad * w)

    def wheel_torque_Nm(self, duty, omega_rad_s):
        return (self.p.torque_per_amp_at_wheel * self.current_A(duty, omega_rad_s)
                - self.friction_Nm(omega_rad_s))

    # Closed forms, for tests and for users sizing a controller.
    def stall_torque_Nm(self, duty: float = 1.0) -> float:
        p = self.p
        current = min(abs(duty) * p.supply_voltage_V / p.resistance_ohm, p.current_limit_A)
        return math.copysign(p.torque_per_amp_at_wheel * current, duty)

    def no_load_speed_rad_s(self, duty: float = 1.0) -> float:
        """Where drive torque meets friction, with Coulomb friction fully developed."""
        p = self.p
        drive = p.torque_per_amp_at_wheel * abs(duty) * p.supply_voltage_V / p.resistance_ohm
        speed = (drive - p.coulomb_friction_Nm) / (
            p.back_emf_damping_Nm_s_rad + p.viscous_friction_Nm_s_rad)
        return math.copysign(max(speed, 0.0), duty)
