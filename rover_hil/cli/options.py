"""Argument types and option groups shared by several subcommands."""

from __future__ import annotations

import math
import sys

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


def _controller_kwargs(options: tuple[str, ...]) -> dict[str, float | str]:
    """``NAME=VALUE`` pairs; a VALUE that reads as a number is passed as one."""
    kwargs: dict[str, float | str] = {}
    for option in options:
        name, sep, value = option.partition("=")
        if not sep or not name.strip() or not value.strip():
            raise click.BadParameter(f"{option!r}: use NAME=VALUE", param_hint="--set")
        try:
            kwargs[name.strip()] = float(value)
        except ValueError:
            kwargs[name.strip()] = value.strip()
    return kwargs


def controller_from(name: str, scenario=None, *, slip_target: float | None = None,
                    velocity_source: str | None = None, options: tuple[str, ...] = ()):
    """A controller from its name: the scenario's settings for it, then the explicit
    options (``--slip-target``, ``--velocity-source``), then ``--set`` pairs."""
    kwargs: dict = dict(getattr(scenario, name, {}) or {}) if scenario is not None else {}
    if name == "slip":
        if slip_target is not None:
            kwargs["target_slip"] = slip_target
        if velocity_source is not None:
            kwargs["estimator"] = velocity_source
    elif slip_target is not None or velocity_source is not None:
        raise click.UsageError("--slip-target and --velocity-source apply to --controller slip")
    kwargs.update(_controller_kwargs(options))
    return _build_controller(name, kwargs)


def _build_controller(name: str, kwargs: dict):
    from rover_hil.host.control import make_controller

    try:
        return make_controller(name, kwargs)
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint="--set") from None


def show_progress(done_s: float, total_s: float, label: str = "") -> None:
    """A status line rewritten in place on a terminal's stderr (a --json stdout stays
    pure; logs and pipes get nothing, so errors stay one sentence)."""
    if sys.stderr.isatty():
        share = 100 * min(done_s / total_s, 1.0) if total_s > 0 else 100.0
        click.echo(f"\r{label}t = {done_s:6.2f} / {total_s:g} s board time ({share:3.0f} %) ",
                   err=True, nl=False)


def end_progress_line() -> None:
    """End a `show_progress` line, if one was drawn."""
    if sys.stderr.isatty():
        click.echo("", err=True)
