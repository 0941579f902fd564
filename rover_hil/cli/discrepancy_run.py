"""``rover-hil discrepancy LOG.csv --kind run``: the workflow on whole run logs."""

from __future__ import annotations

import json
from pathlib import Path

import click

from rover_hil.discrepancy.errors import DiscrepancyError
from rover_hil.discrepancy.report import check_out_dir, jsonable
from rover_hil.discrepancy.runs.fit import candidate_names
from rover_hil.discrepancy.runs.log import read_run_log
from rover_hil.discrepancy.runs.outputs import headline, write_run_outputs
from rover_hil.discrepancy.runs.replay import Replay
from rover_hil.discrepancy.runs.workflow import run_log_discrepancy
from rover_hil.discrepancy.settings import Settings
from rover_hil.plant.terrain import TerrainError
from rover_hil.scenarios import resolve_terrain
from rover_hil.wheel.errors import WheelModelError
from rover_hil.wheel.model import WheelModel

# Options of the single-wheel workflow that mean nothing for run logs.
WHEEL_ONLY = ("columns", "where", "holdout", "rig_file", "calibrate_names", "bounds",
              "wheel_radius", "wheel_width", "soil_mode", "starts")


def _terrains(terrains: tuple[str, ...], count: int) -> list[dict]:
    if not terrains:
        raise click.BadParameter("a run log needs the terrain it was driven on: give "
                                 "--terrain (a scenario or a terrain spec, e.g. fig12)",
                                 param_hint="--terrain")
    if len(terrains) not in (1, count):
        raise click.BadParameter(f"give one --terrain for every log ({count}), or one for all, "
                                 f"not {len(terrains)}", param_hint="--terrain")
    try:
        specs = [resolve_terrain(t) for t in terrains]
    except TerrainError as exc:
        raise click.BadParameter(str(exc), param_hint="--terrain") from None
    return specs * count if len(specs) == 1 else specs


def analyse_runs(logs: tuple[Path, ...], terrains: tuple[str, ...], holdout_logs: tuple[Path, ...],
                 start: WheelModel, start_name: str, library, noise: dict, out_dir: Path,
                 force: bool, plots: bool, as_json: bool, quiet: bool, workers: int = 1) -> None:
    for name in library or ():
        if name not in candidate_names():
            raise click.BadParameter(f"unknown effect '{name}' for a run log; known: "
                                     f"{', '.join(candidate_names())}", param_hint="--effects")
    specs = _terrains(terrains, len(logs) + len(holdout_logs))
    if start.options.vertical_balance:
        raise click.BadParameter("the plant cannot run a model that solves the vertical "
                                 "balance (it integrates the kinetic sinkage as a lag)",
                                 param_hint="--params")
    try:
        check_out_dir(out_dir, force=force)
        replays = [Replay(read_run_log(path), spec) for path, spec in zip(logs, specs, strict=False)]
        held = [Replay(read_run_log(path), spec)
                for path, spec in zip(holdout_logs, specs[len(logs):], strict=True)]
        settings = Settings(library=library, noise=noise,
                            progress=None if quiet else (lambda m: click.echo(m, err=True)))
        result = run_log_discrepancy(replays, start.physical(), held or None, settings,
                                     workers=workers)
        extra = {"command": {"logs": [str(p) for p in logs], "terrain": list(terrains),
                             "holdout_logs": [str(p) for p in holdout_logs],
                             "params": start_name}}
        summary = write_run_outputs(result, out_dir, plots=plots, extra=extra)
    except (DiscrepancyError, WheelModelError) as exc:
        raise click.ClickException(str(exc)) from None
    except KeyboardInterrupt:  # nothing is written before the end: nothing half done
        raise click.Abort() from None
    if as_json:
        click.echo(json.dumps(jsonable(summary), indent=1))
        return
    click.echo(headline(summary))
    for c in summary["data"]["channels"]:
        before = summary["baseline"]["holdout_rmse"].get(c)
        after = summary["final"]["holdout_rmse"].get(c)
        if before is not None and after is not None:
            click.echo(f"  held-out RMSE {c}: baseline {before:.4g} → final {after:.4g}")
    click.echo(f"  wrote {out_dir / 'report.md'}")


__all__ = ["WHEEL_ONLY", "analyse_runs"]
