"""Rover effects of the drive train: friction in the gearmotors, a PWM driver's deadband,
and a rolling radius other than the nominal one."""

from __future__ import annotations

import math

from .base import RoverEffect, RoverParameter


class MotorFriction(RoverEffect):
    """More friction in the gearmotors than the motor model has: a Coulomb torque
    T_c·tanh(ω/ω_c) and a viscous torque b·ω, both at the wheel, added to the model's own
    (`rover_hil.wheel.motor`)."""

    def plant_parameters(self, values, p):
        coulomb_Nm, viscous_Nm_s_rad = values
        p["t_coulomb"] += coulomb_Nm
        p["visc"] += viscous_Nm_s_rad


MOTOR_FRICTION = MotorFriction(
    name="motor_friction",
    parameters=(RoverParameter("coulomb_Nm", "N·m", 0.0, (0.0, 1.0)),
                RoverParameter("viscous_Nm_s_rad", "N·m·s/rad", 0.0, (0.0, 0.2))),
    channels=("omega_rad_s", "current_A", "velocity_m_s"),
    description="Extra gearmotor friction at the wheel: Coulomb T_c·tanh(ω/ω_c) plus "
                "viscous b·ω, against the motor's torque.",
    source="Armstrong-Hélouvry, Dupont & Canudas de Wit 1994, Automatica 30:1083–1138 "
           "(Coulomb + viscous friction of machines)",
    scope="drive",
)


class PwmDeadband(RoverEffect):
    """The driver outputs no voltage for duties below the deadband δ and scales the rest
    onto the full range: d' = sign(d)·max(0, |d| − δ)/(1 − δ)."""

    def duty(self, values, duty):
        (deadband,) = values
        magnitude = abs(duty) - deadband
        if magnitude <= 0.0:
            return 0.0
        return math.copysign(magnitude / (1.0 - deadband), duty)


PWM_DEADBAND = PwmDeadband(
    name="pwm_deadband",
    parameters=(RoverParameter("deadband", "duty", 0.0, (0.0, 0.3)),),
    channels=("omega_rad_s", "current_A", "velocity_m_s"),
    description="The motor driver passes no voltage below a duty δ and scales the rest: "
                "d' = sign(d)·max(0, |d| − δ)/(1 − δ).",
    source="Tao & Kokotović 1994, IEEE Trans. Automatic Control 39:59–68 (dead-zone "
           "actuator model)",
    scope="drive",
)


class WheelRadiusError(RoverEffect):
    """The wheel rolls on an effective radius r_e = r·(1 + ε) in the kinematics of eq. (1),
    s = (r_e·ω − v)/max(r_e·ω, v), while the host (and the model) take the nominal r: the
    slip it estimates is biased. The soil contact keeps the wheel's geometric radius."""

    def plant_parameters(self, values, p):
        (error,) = values
        p["r_roll"] = p["r"] * (1.0 + error)


WHEEL_RADIUS_ERROR = WheelRadiusError(
    name="wheel_radius_error",
    parameters=(RoverParameter("radius_error", "1", 0.0, (-0.2, 0.2)),),
    channels=("velocity_m_s", "omega_rad_s"),
    description="Effective rolling radius r·(1 + ε) in eq. (1)'s kinematics instead of the "
                "nominal r (grousers, tyre deflection, a worn rim); biases the host's slip.",
    source="Wong 2008, Theory of Ground Vehicles, 4th ed., Wiley, §1.3 (effective rolling "
           "radius and the slip it defines)",
    scope="drive",
)

__all__ = ["MOTOR_FRICTION", "PWM_DEADBAND", "WHEEL_RADIUS_ERROR"]
