"""Argument types and option groups shared by several subcommands."""

from __future__ import annotations

import math

import click
import numpy as np

from rover_hil.wheel.options import (
    COHESION_UNITS,
    EXIT_ANGLE_MODES,
    REAR_STRESS_MODES,
    STATIC_SINKAGE_MODES,
    ModelOptions,
)
from rover_hil.wheel.parameters import ParameterError, load_parameter_set

_MAX_POINTS = 100_000


def parse_number_list(text: str, name: str = "value") -> np.ndarray:
    """A value, a comma-separated list, or start:stop:step with stop included."""
    text = text.strip()
    try:
        if ":" in text:
            parts = [float(p) for p in text.split(":")]
            if len(parts) != 3:
                raise ValueError
            start, stop, step = parts
            if step == 0 or (stop - start) / step < 0:
                raise click.BadParameter(
                    f"{name} range {text!r}: step must be non-zero and point from start to stop"
                )
            count = int(math.floor((stop - start) / step + 1e-9)) + 1
            if count > _MAX_POINTS:
                raise click.BadParameter(f"{name} range {text!r} has {count} points (max {_MAX_POINTS})")
            return np.round(start + step * np.arange(count), 12)
        values = np.array([float(p) for p in text.split(",") if p.strip()])
    except ValueError:
        raise click.BadParameter(
            f"{name} {text!r}: give a number, a comma-separated list or start:stop:step"
        ) from None
    if values.size == 0:
        raise click.BadParameter(f"{name}: no value given")
    if not np.all(np.isfinite(values)):
        raise click.BadParameter(f"{name} {text!r}: values must be finite")
    return values


def load_params(value: str):
    try:
        return load_parameter_set(value)
    except ParameterError as exc:
        raise click.BadParameter(str(exc), param_hint="--params") from None


def model_option_flags(function):
    """The open points of the printed equations, as flags."""
    decorators = [
        click.option("--exit-angle", type=click.Choice(EXIT_ANGLE_MODES),
                     default=ModelOptions.exit_angle, show_default=True,
                     help="Reading of eq. (14)."),
        click.option("--rear-stress", type=click.Choice(REAR_STRESS_MODES),
                     default=ModelOptions.rear_stress, show_default=True,
                     help="Normal stress behind θm (eq. 6)."),
        click.option("--cohesion-unit", type=click.Choice(tuple(COHESION_UNITS)),
                     default=ModelOptions.cohesion_unit, show_default=True,
                     help="Unit of the parameter set's cohesion number."),
        click.option("--vertical-balance/--no-vertical-balance",
                     default=ModelOptions.vertical_balance, show_default=True,
                     help="Solve the entry angle so that eq. (3) carries the load."),
        click.option("--static-sinkage", type=click.Choice(STATIC_SINKAGE_MODES),
                     default=ModelOptions.static_sinkage, show_default=True,
                     help="Integrand of eq. (10)."),
        click.option("--literal", is_flag=True,
                     help="Every open point read literally, as printed (overrides the above)."),
    ]
    for decorator in reversed(decorators):
        function = decorator(function)
    return function


def model_options_from(kwargs: dict) -> ModelOptions:
    from rover_hil.wheel.options import LITERAL
    flags = {k: kwargs.pop(k) for k in
             ("exit_angle", "rear_stress", "cohesion_unit", "vertical_balance", "static_sinkage")}
    literal = kwargs.pop("literal")
    return LITERAL if literal else ModelOptions(**flags)
