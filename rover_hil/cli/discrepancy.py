"""``rover-hil discrepancy``: where the wheel model and measurements disagree, and why."""

from __future__ import annotations

import json
import math
import os
from dataclasses import fields, replace
from pathlib import Path

import click

from rover_hil.discrepancy.dataset import (
    CHANNELS,
    load_dataset,
    parse_column_mapping,
    parse_row_filter,
)
from rover_hil.discrepancy.errors import DiscrepancyError
from rover_hil.discrepancy.parameters import SOIL_PARAMETERS
from rover_hil.discrepancy.report import check_out_dir, jsonable, load_rig, write_outputs
from rover_hil.discrepancy.workflow import Settings, run_discrepancy
from rover_hil.wheel.effects import LIBRARY
from rover_hil.wheel.errors import WheelModelError
from rover_hil.wheel.model import WheelModel, load_model
from rover_hil.wheel.options import ModelOptions
from rover_hil.wheel.parameters import WheelGeometry

from .options import load_params, model_option_flags, model_options_from

# Input the workflow cannot use: bad data, model files, effect names.
_USER_ERRORS = (DiscrepancyError, WheelModelError)
# The model-option flags: a model file fixes these, so giving one too is a conflict.
_OPTION_FLAGS = (*(f.name for f in fields(ModelOptions)), "literal")


def _split_list(values, what: str) -> tuple[str, ...] | None:
    items = tuple(v.strip() for text in values for v in text.split(",") if v.strip())
    return items or None


def _parse_noise(values) -> dict[str, float]:
    out = {}
    for text in (v for item in values for v in item.split(",") if v.strip()):
        name, sep, number = text.partition("=")
        name = name.strip()
        if not sep or name not in CHANNELS:
            raise click.BadParameter(
                f"{text!r}: write CHANNEL=SIGMA with CHANNEL one of {', '.join(CHANNELS)}",
                param_hint="--noise")
        try:
            sigma = float(number)
        except ValueError:
            raise click.BadParameter(f"{text!r}: {number!r} is not a number",
                                     param_hint="--noise") from None
        if not sigma > 0:
            raise click.BadParameter(f"{text!r}: σ must be positive", param_hint="--noise")
        out[name] = sigma
    return out


def _parse_run_noise(values) -> dict[str, float]:
    from rover_hil.discrepancy.runs.log import CHANNELS as RUN_CHANNELS

    out = {}
    for text in (v for item in values for v in item.split(",") if v.strip()):
        name, _, number = text.partition("=")
        try:
            sigma = float(number)
        except ValueError:
            sigma = float("nan")
        if name.strip() not in RUN_CHANNELS or not sigma > 0:
            raise click.BadParameter(f"{text!r}: write COLUMN=SIGMA with COLUMN one of "
                                     f"{', '.join(RUN_CHANNELS)} and σ > 0", param_hint="--noise")
        out[name.strip()] = sigma
    return out


def _starting_model(ctx, params_name: str | None, flags: dict, radius, width) -> WheelModel:
    explicit = [name for name in _OPTION_FLAGS
                if ctx.get_parameter_source(name) not in (click.core.ParameterSource.DEFAULT,
                                                          None)]
    if params_name and params_name.endswith(".json"):
        if explicit:
            raise click.BadParameter(
                f"{Path(params_name).name} fixes the model options; drop "
                + ", ".join("--" + n.replace("_", "-") for n in explicit),
                param_hint="--params")
        try:
            model = load_model(params_name)
        except _USER_ERRORS as exc:
            raise click.BadParameter(str(exc), param_hint="--params") from None
        for name in _OPTION_FLAGS:
            flags.pop(name, None)
    else:
        model = WheelModel(load_params(params_name or "paper-dry-sand"),
                           model_options_from(flags))
    if radius is not None or width is not None:
        wheel = model.parameters.wheel
        geometry = WheelGeometry(
            radius_m=wheel.radius_m if radius is None else radius,
            width_m=wheel.width_m if width is None else width,
            # A shear radius set for the old rim does not carry over to a new one.
            shear_radius_m=wheel.shear_radius_m if radius is None else None,
        )
        model = replace(model, parameters=replace(model.parameters, wheel=geometry))
    return model


@click.command()
@click.argument("data", nargs=-1, required=True, type=click.Path(dir_okay=False, path_type=Path))
@click.option("--kind", type=click.Choice(("wheel", "run")), default="wheel", show_default=True,
              help="wheel: DATA is one CSV of steady-state single-wheel points; run: DATA are "
                   "run logs (drive --log, or can-decode's CSV), replayed open loop through the "
                   "plant and fitted jointly.")
@click.option("--terrain", "terrains", multiple=True, metavar="SPEC|SCENARIO",
              help="--kind run: the terrain each log was driven on (one for all, or one per "
                   "log, then per --holdout-log, in order).")
@click.option("--holdout-log", "holdout_logs", multiple=True, metavar="LOG",
              type=click.Path(dir_okay=False, path_type=Path),
              help="--kind run: a log never fitted, scored before and after (default: the "
                   "last third of every log is held out).")
@click.option("--columns", "columns", multiple=True, metavar="MAP",
              help="Map file columns to fields: TARGET=COLUMN, TARGET=COLUMN*FACTOR or "
                   "TARGET=COLUMN/DIVISOR, comma-separated or repeated. Targets: slip, load_N, "
                   "drawbar_pull_N, torque_Nm, sinkage_m, experiment. Example: "
                   "drawbar_pull_N=Fx_drawbar_N,load_N=Fz_load_N,sinkage_m=sinkage_mm*0.001")
@click.option("--where", "where", multiple=True, metavar="COND",
              help="Keep rows where COLUMN=VALUE (or !=, <, <=, >, >=); repeat to combine "
                   "(all must hold). COLUMN is a file column or a mapped field.")
@click.option("--holdout", "holdout", multiple=True, metavar="COND",
              help="Rows to hold out, same syntax as --where: never used in fitting, scored "
                   "before and after. Without it, each experiment (or load) is held out in "
                   "turn.")
@click.option("--params", "params_name", default=None, metavar="NAME|FILE",
              help="Starting parameters: a named set (default paper-dry-sand), a TOML file, "
                   "or the model.json of an earlier run (then the model options come from it "
                   "and its calibration becomes a prior, see --soil).")
@click.option("--soil", "soil_mode", type=click.Choice(("free", "prior", "fixed")),
              default=None,
              help="free: calibrate the soil from these data alone; prior: calibrate within "
                   "the uncertainty of the earlier run in --params model.json (the same soil "
                   "measured with another wheel); fixed: keep the soil as given, fit only "
                   "effects. Default: prior for a model.json with a calibration, else free.")
@click.option("--calibrate", "calibrate_names", multiple=True, metavar="NAMES",
              help="Soil parameters to calibrate (comma-separated). Default: "
                   "friction_angle_deg, shear_deformation_m, cohesion_Pa, c2_m, and with a "
                   "sinkage channel also bekker_modulus_N_m_n2, n. Known: "
                   + ", ".join(SOIL_PARAMETERS) + ".")
@click.option("--bound", "bounds", multiple=True, metavar="NAME=LO:HI",
              help="Plausible range of a soil parameter for the soil measured, in place of the "
                   "library's generic one (repeatable), e.g. cohesion_Pa=0:1000 for a dry sand.")
@click.option("--rig", "rig_file", default=None, metavar="FILE",
              type=click.Path(dir_okay=False, path_type=Path),
              help="The rig.json of an earlier run on the same test bed: its instrument "
                   "effects (sensor offsets) are tested here within that run's uncertainty.")
@click.option("--effects", "effect_names", multiple=True, metavar="NAMES",
              help="Library effects to test (comma-separated); default all "
                   "(see rover-hil effects).")
@click.option("--noise", "noise", multiple=True, metavar="CHANNEL=SIGMA",
              help="Measurement noise σ of a channel (SI units) instead of estimating it from "
                   "replicates or successive differences.")
@click.option("--wheel-radius", type=click.FloatRange(min=0.0, min_open=True), default=None,
              metavar="M", help="Override the wheel radius [m].")
@click.option("--wheel-width", type=click.FloatRange(min=0.0, min_open=True), default=None,
              metavar="M", help="Override the wheel width [m].")
@model_option_flags
@click.option("--starts", type=click.IntRange(1, 50), default=6, show_default=True,
              help="Starts of the baseline calibration (the given set plus a Latin hypercube).")
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Directory for report.md, summary.json, model.json and the plots.")
@click.option("--force", is_flag=True,
              help="Write into an --out folder that already holds files (an earlier run).")
@click.option("--no-plots", is_flag=True, help="Skip the figures.")
@click.option("--json", "as_json", is_flag=True,
              help="Print summary.json to stdout (progress stays on stderr).")
@click.option("--quiet", is_flag=True, help="No progress messages.")
@click.option("--workers", type=click.IntRange(1, 64), default=None,
              help="--kind run: fit the candidate effects in this many processes at once "
                   "(default: the CPUs this process may use, at most 7; the result is the "
                   "same).")
@click.pass_context
def discrepancy(ctx, data, kind, terrains, holdout_logs, columns, where, holdout, params_name,
                soil_mode, calibrate_names,
                bounds, rig_file, effect_names, noise, wheel_radius, wheel_width, starts, out_dir,
                force, no_plots, as_json, quiet, workers, **flags):
    """Find where the wheel model and the measurements in DATA disagree, name the missing
    effect, add it, and show the gap shrink.

    DATA is a CSV of steady-state single-wheel points: slip, load_N and one or more of
    drawbar_pull_N, torque_Nm, sinkage_m (other names and units via --columns), optional
    experiment (points measured together). With --kind run, DATA are run logs (the
    emulated rover or the real one), replayed through the plant with the duties the host
    commanded, and the rover effects are tested (docs/discrepancy-runs.md). Results go
    to --out DIR.

    \b
    Examples:
      rover-hil discrepancy rover_hil/data/yoshida-dp-vs-slip.csv \\
          --where source=experiment --holdout load_N=34.3 --out out/paper
      # the same soil with two wheels: calibrate on the smooth one, then test the other
      rover-hil discrepancy cmu.csv --columns drawbar_pull_N=Fx_drawbar_N,load_N=Fz_load_N \\
          --where wheel=smooth --where beta_deg=0 --where 'slip>-0.05' \\
          --wheel-radius 0.058 --wheel-width 0.05 --out out/smooth
      rover-hil discrepancy cmu.csv --columns drawbar_pull_N=Fx_drawbar_N,load_N=Fz_load_N \\
          --where wheel=grouser --where beta_deg=0 --where 'slip>-0.05' \\
          --params out/smooth/model.json --rig out/smooth/rig.json --out out/grouser
      # a run log of the rover on the fig12 terrain, a second one held out
      rover-hil discrepancy run.csv --kind run --terrain fig12 --holdout-log run2.csv \\
          --out out/run
    """
    if kind == "run":
        from .discrepancy_run import WHEEL_ONLY, analyse_runs

        given = [p.opts[0] for p in ctx.command.params if p.name in WHEEL_ONLY
                 and ctx.get_parameter_source(p.name) not in (click.core.ParameterSource.DEFAULT,
                                                              None)]
        if given:
            raise click.UsageError(f"{given[0]} is for single-wheel data, not --kind run")
        if workers is None:
            workers = min(7, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
                          else os.cpu_count() or 1)
        start = _starting_model(ctx, params_name, flags, None, None)
        analyse_runs(data, terrains, holdout_logs, start, params_name or "paper-dry-sand",
                     _split_list(effect_names, ""), _parse_run_noise(noise), out_dir, force,
                     not no_plots, as_json, quiet, workers)
        return
    if terrains or holdout_logs or workers is not None:
        raise click.UsageError("--terrain, --holdout-log and --workers are for --kind run")
    if len(data) != 1:
        raise click.UsageError(f"--kind wheel takes one DATA file, not {len(data)}")
    data = data[0]
    try:
        # Before any fitting: a folder that cannot be written fails now, not after the fit.
        check_out_dir(out_dir, force=force)
        rig = load_rig(rig_file) if rig_file is not None else {}
        mapping = {}
        for text in columns:
            mapping.update(parse_column_mapping(text))
        filters = [parse_row_filter(t) for t in where]
        holdout_filters = [parse_row_filter(t) for t in holdout]
        dataset = load_dataset(data, mapping, filters)
    except _USER_ERRORS as exc:
        raise click.ClickException(str(exc)) from None
    start = _starting_model(ctx, params_name, flags, wheel_radius, wheel_width)
    held = None
    if holdout_filters:
        try:
            mask = dataset.mask(holdout_filters)
        except _USER_ERRORS as exc:
            raise click.BadParameter(str(exc), param_hint="--holdout") from None
        described = " ".join(f.describe() for f in holdout_filters)
        if not mask.any():
            raise click.BadParameter(f"no rows match {described}", param_hint="--holdout")
        if mask.all():
            raise click.BadParameter(f"every row matches {described}; nothing left to fit",
                                     param_hint="--holdout")
        held = dataset.subset(mask)
        dataset = dataset.subset(~mask)
    if soil_mode is None:
        soil_mode = "prior" if start.calibration else "free"
    if soil_mode == "prior" and not start.calibration:
        raise click.BadParameter("--soil prior needs --params pointing at the model.json of an "
                                 "earlier discrepancy run", param_hint="--soil")
    library = _split_list(effect_names, "--effects")
    soil_names = _split_list(calibrate_names, "--calibrate")
    for name in library or ():
        if name not in LIBRARY:
            raise click.BadParameter(f"unknown effect '{name}'; known: {', '.join(LIBRARY)}",
                                     param_hint="--effects")
    for name in soil_names or ():
        if name not in SOIL_PARAMETERS:
            raise click.BadParameter(
                f"unknown soil parameter '{name}'; known: {', '.join(SOIL_PARAMETERS)}",
                param_hint="--calibrate")
    settings = Settings(
        soil_parameters=soil_names, bounds=_parse_bounds(bounds), library=library,
        soil_mode=soil_mode,
        noise=_parse_noise(noise), starts=starts, rig=rig,
        progress=None if quiet else (lambda message: click.echo(message, err=True)),
    )
    try:
        result = run_discrepancy(dataset, start, held, settings)
    except _USER_ERRORS as exc:
        raise click.ClickException(str(exc)) from None
    extra = {"command": {"data": str(data), "where": list(where), "holdout": list(holdout),
                         "columns": list(columns), "params": params_name or "paper-dry-sand",
                         "bounds": list(bounds),
                         "rig": None if rig_file is None else str(rig_file)}}
    try:
        summary = write_outputs(result, out_dir, plots=not no_plots, extra=extra)
    except _USER_ERRORS as exc:
        raise click.ClickException(str(exc)) from None
    if as_json:
        click.echo(json.dumps(jsonable(summary), indent=1))
    else:
        from rover_hil.discrepancy.report import headline

        click.echo(headline(summary))
        for c in summary["data"]["channels"]:
            start = (summary["start"]["holdout_rmse"] or {}).get(c)
            before = summary["baseline"]["holdout_rmse"].get(c)
            after = summary["final"]["holdout_rmse"].get(c)
            click.echo(f"  held-out RMSE {c}: start {start:.4g}, baseline {before:.4g} → "
                       f"final {after:.4g}")
        click.echo(f"  wrote {out_dir / 'report.md'}")


def _parse_bounds(pairs: tuple[str, ...]) -> dict[str, tuple[float, float]]:
    bounds = {}
    for pair in pairs:
        name, sep, span = pair.partition("=")
        lo, colon, hi = span.partition(":")
        try:
            if not sep or not colon:
                raise ValueError
            low, high = float(lo), float(hi)
        except ValueError:
            raise click.BadParameter(f"{pair!r}: use NAME=LO:HI, e.g. cohesion_Pa=0:1000",
                                     param_hint="--bound") from None
        name = name.strip()
        if name not in SOIL_PARAMETERS:
            raise click.BadParameter(f"unknown soil parameter '{name}'; known: "
                                     f"{', '.join(SOIL_PARAMETERS)}", param_hint="--bound")
        if not (math.isfinite(low) and math.isfinite(high) and low < high):
            raise click.BadParameter(f"{pair!r}: need finite LO < HI", param_hint="--bound")
        bounds[name] = (low, high)
    return bounds


commands = [discrepancy]
