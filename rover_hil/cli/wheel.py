"""``rover-hil wheel``: the single-wheel test bed as a calculator."""

from __future__ import annotations

import json
from dataclasses import fields

import click
import numpy as np

from rover_hil.wheel.effects import LIBRARY
from rover_hil.wheel.errors import WheelModelError
from rover_hil.wheel.model import WheelModel, load_model
from rover_hil.wheel.options import ModelOptions

from .options import load_params, model_option_flags, model_options_from, parse_number_list

# The model-option flags: a model file fixes these, so giving one too is a conflict.
_OPTION_FLAGS = (*(f.name for f in fields(ModelOptions)), "literal")

_COLUMNS = (
    ("slip", "slip", "{:7.3f}"),
    ("load_N", "load N", "{:8.2f}"),
    ("drawbar_pull_N", "DP N", "{:8.3f}"),
    ("torque_Nm", "torque N·m", "{:10.4f}"),
    ("vertical_force_N", "Fz(3) N", "{:8.2f}"),
    ("sinkage_static_m", "hs mm", "{:7.2f}"),
    ("sinkage_kinetic_m", "hk mm", "{:7.2f}"),
    ("theta_f_rad", "θf °", "{:6.1f}"),
    ("theta_r_rad", "θr °", "{:6.1f}"),
)
_DISPLAY_SCALE = {"sinkage_static_m": 1e3, "sinkage_kinetic_m": 1e3,
                  "theta_f_rad": 180 / np.pi, "theta_r_rad": 180 / np.pi}


def format_table(records: list[dict]) -> str:
    header = "  ".join(f"{title:>{len(fmt.format(0.0))}}" for _, title, fmt in _COLUMNS)
    lines = [header]
    for rec in records:
        lines.append("  ".join(
            fmt.format(rec[key] * _DISPLAY_SCALE.get(key, 1.0)) for key, _, fmt in _COLUMNS
        ))
    return "\n".join(lines)


@click.command()
@click.option("--load", "load_text", default="24.5", show_default=True,
              help="Vertical load W in N: a value, a list or start:stop:step.")
@click.option("--slip", "slip_text", default="0:1:0.1", show_default=True,
              help="Slip ratio s in [-1, 1]: a value, a list or start:stop:step.")
@click.option("--params", "params_name", default=None,
              help="A named parameter set or a TOML file  [default: paper-dry-sand].")
@click.option("--model", "model_path", default=None, metavar="FILE",
              help="A fitted model (model.json from rover-hil discrepancy): parameters, "
                   "options and effects.")
@click.option("--effect", "effect_texts", multiple=True, metavar="NAME=VALUE",
              help="Switch an effect on (repeatable), on top of --params or --model; "
                   "see rover-hil effects.")
@model_option_flags
@click.option("--json", "as_json", is_flag=True, help="Print a JSON list of records.")
@click.pass_context
def wheel(ctx, load_text, slip_text, params_name, model_path, effect_texts, as_json, **flags):
    """Drawbar pull, torque and sinkage of one wheel at steady state.

    Every combination of the given loads and slips is evaluated."""
    slips = parse_number_list(slip_text, "--slip")
    loads = parse_number_list(load_text, "--load")
    if np.any(np.abs(slips) > 1.0):
        raise click.BadParameter("slip ratios lie in [-1, 1]", param_hint="--slip")
    if np.any(loads <= 0.0):
        raise click.BadParameter("loads must be positive (N)", param_hint="--load")
    model = _model(ctx, params_name, model_path, flags)
    for text in effect_texts:
        name, value = _parse_effect(text)
        try:
            model = model.with_effect(name, value)
        except WheelModelError as exc:
            raise click.BadParameter(str(exc), param_hint="--effect") from None
    load_grid, slip_grid = np.meshgrid(loads, slips, indexing="ij")
    result = model.evaluate(slip_grid, load_grid)
    for problem in model.outside_validity(result):
        click.echo(f"warning: {problem}", err=True)
    records = result.records()
    if as_json:
        click.echo(json.dumps(records, indent=1))
    else:
        click.echo(format_table(records))


def _parse_effect(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    name = name.strip()
    if not sep:
        raise click.BadParameter(f"{text!r}: write NAME=VALUE, e.g. grouser=0.01",
                                 param_hint="--effect")
    if name not in LIBRARY:
        raise click.BadParameter(f"unknown effect '{name}'; known: {', '.join(LIBRARY)}",
                                 param_hint="--effect")
    try:
        number = float(value)
    except ValueError:
        raise click.BadParameter(f"{text!r}: {value.strip()!r} is not a number",
                                 param_hint="--effect") from None
    if not np.isfinite(number):
        raise click.BadParameter(f"{text!r}: the value must be finite", param_hint="--effect")
    return name, number


def _model(ctx, params_name, model_path, flags) -> WheelModel:
    if model_path is None:
        return WheelModel(load_params(params_name or "paper-dry-sand"), model_options_from(flags))
    if params_name is not None:
        raise click.BadParameter("give --model or --params, not both", param_hint="--model")
    explicit = [n for n in _OPTION_FLAGS
                if ctx.get_parameter_source(n) not in (click.core.ParameterSource.DEFAULT, None)]
    if explicit:
        raise click.BadParameter(
            "the model file fixes the model options; drop "
            + ", ".join("--" + n.replace("_", "-") for n in explicit), param_hint="--model")
    try:
        return load_model(model_path)
    except WheelModelError as exc:
        raise click.BadParameter(str(exc), param_hint="--model") from None


commands = [wheel]
