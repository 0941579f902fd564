"""``rover-hil campaign``: many runs of the harness on Dask, into a Parquet table and a report."""

from __future__ import annotations

import importlib.util
import os
import sys
import time
from pathlib import Path

import click


@click.command(short_help="Many runs over controllers, slopes, soils, seeds and faults, on Dask.")
@click.argument("campaign_file", metavar="CAMPAIGN.toml",
                type=click.Path(dir_okay=False, path_type=Path))
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path), required=True,
              help="Folder for the results table (results/*.parquet), report.md and its plots.")
@click.option("--workers", type=click.IntRange(min=1, max=1024), default=None,
              help="Worker processes of the embedded Dask LocalCluster, one thread each.  "
                   "[default: one per CPU this process may use]")
@click.option("--scheduler", default=None, metavar="tcp://HOST:PORT",
              help="Run on this Dask scheduler's workers instead (they need rover-hil "
                   "installed; per-run logs need a folder they all reach).")
@click.option("--link", type=click.Choice(("serial", "can", "none")), default="serial",
              show_default=True,
              help="serial or can: the real harness, boards and plant in a child `rover-hil "
                   "emulate` over a pty (or an emulated CAN adapter), lockstep; none: the same "
                   "boards, plant and station in one process on an in-memory cable.")
@click.option("--resume", is_flag=True,
              help="Finish the campaign in --out: run only what its table lacks (and the runs "
                   "that could not run).")
@click.option("--logs", "keep_logs", is_flag=True,
              help="Keep each run's link.csv, truth.csv and inputs in OUT/runs/KEY.")
def campaign(campaign_file, out_dir, workers, scheduler, link, resume, keep_logs):
    """Run the campaign in CAMPAIGN.toml: every run is one controller on one scenario in
    lockstep, a pure function of its parameters (its key) and the campaign seed.

    Writes one Parquet row per run as runs finish (OUT/results), prints progress, and at
    the end OUT/report.md with pass-rate heat maps, metric distributions and the worst
    runs with a command that replays each alone. SIGINT, SIGTERM or SIGHUP stop it: the
    finished runs are written, --resume does the rest; the exit status is then 128 + the
    signal's number and no report is written."""
    from rover_hil.campaign.axes import CampaignError
    from rover_hil.campaign.engine import EngineError, open_cluster, run_campaign
    from rover_hil.campaign.report import write_report
    from rover_hil.campaign.runs import plan
    from rover_hil.campaign.spec import load_campaign
    from rover_hil.campaign.table import merged, read_rows
    from rover_hil.host.shutdown import Interrupted, StopSignals
    from rover_hil.outputs import OutputError, check_folder, write_atomically

    missing = [name for name in ("distributed", "pyarrow") if importlib.util.find_spec(name) is None]
    if missing:
        raise click.ClickException(f"rover-hil campaign needs {' and '.join(missing)}: "
                                   "pip install 'rover-hil[campaign]'")
    if workers is not None and scheduler is not None:
        raise click.UsageError("give either --workers (a local cluster) or --scheduler, not both")
    if scheduler is None and workers is None:
        workers = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    try:
        chosen = load_campaign(campaign_file)
        runs = plan(chosen, link)
    except CampaignError as exc:
        raise click.ClickException(str(exc)) from None
    rows = []
    try:
        check_folder(out_dir, "campaign folder", force=True)
        if resume and out_dir.is_dir():
            rows = merged(read_rows(out_dir))
        elif out_dir.is_dir() and any(out_dir.iterdir()):
            raise OutputError(f"the campaign folder {out_dir} already holds files: --resume "
                              "finishes the campaign in it, or choose another --out")
    except OutputError as exc:
        raise click.ClickException(str(exc)) from None
    seeds = {row["campaign_seed"] for row in rows}
    if seeds - {chosen.seed}:
        raise click.ClickException(f"{out_dir} holds runs of campaign seed "
                                   f"{', '.join(map(str, sorted(seeds)))}, not {chosen.seed}: "
                                   "choose another --out")
    keys = {run.key for run in runs}
    done = {row["key"] for row in rows if row.get("error") is None and row["key"] in keys}
    out_dir.mkdir(parents=True, exist_ok=True)
    write_atomically(out_dir / "campaign.toml", campaign_file.read_bytes(), "campaign copy")
    logs_dir = str((out_dir / "runs").resolve()) if keep_logs else None
    stops = StopSignals()
    started = time.monotonic()
    try:
        with stops, open_cluster(workers, scheduler) as (client, dashboard):
            where = scheduler or f"a local Dask cluster of {workers} worker process(es)"
            click.echo(f"campaign {chosen.name}: {len(runs)} runs ({len(done)} already in "
                       f"{out_dir}), link {link}, on {where}", err=True)
            if dashboard:
                bare = scheduler is None and importlib.util.find_spec("bokeh") is None
                click.echo(f"Dask dashboard: {dashboard}"
                           + (" (it needs bokeh: pip install bokeh)" if bare else ""), err=True)
            progress = run_campaign(client, runs, out_dir=out_dir, link=link,
                                    criteria=chosen.criteria, campaign_seed=chosen.seed,
                                    done_keys=done, logs_dir=logs_dir, on_progress=_show)
    except EngineError as exc:
        raise click.ClickException(str(exc)) from None
    except (Interrupted, KeyboardInterrupt):
        _end_line()
        click.echo(f"interrupted by {stops.name or 'SIGINT'}: the finished runs are in "
                   f"{out_dir / 'results'}; `--resume` runs the rest; no report written", err=True)
        sys.exit(128 + (stops.signum or 2))
    _end_line()
    final = [row for row in merged(read_rows(out_dir)) if row["key"] in keys]
    report = write_report(out_dir, chosen, runs, final, link)
    passed = sum(bool(row["passed"]) for row in final)
    click.echo(f"{len(final)} runs: {passed} passed, {len(final) - passed} failed "
               f"({progress.done} run now in {time.monotonic() - started:.1f} s); "
               f"table {out_dir / 'results'}, report {report}")


_last_line = [0.0]


def _show(progress) -> None:
    """Progress on stderr: in place on a terminal, else a line every 10 s."""
    if sys.stderr.isatty():
        click.echo(f"\r{progress.line()} ", err=True, nl=False)
    elif time.monotonic() - _last_line[0] >= 10.0:
        click.echo(progress.line(), err=True)
        _last_line[0] = time.monotonic()


def _end_line() -> None:
    if sys.stderr.isatty():
        click.echo("", err=True)


commands = [campaign]
