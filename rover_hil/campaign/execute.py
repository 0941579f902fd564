"""One campaign run on whichever machine runs it: its inputs written, the harness run, one
table row back.

`execute_run` is what a Dask worker runs. The run happens in a folder of its own: under
``logs_dir``/KEY when per-run logs are kept (a folder every worker can reach), else a
temporary one, removed after. ``link`` is ``serial`` or ``can`` (the real harness: boards
and plant in a child ``rover-hil emulate``, `rover_hil.scenarios.run.run_scenario`) or
``none`` (the same code in this process, `rover_hil.campaign.in_process`). A run that
fails to start or finish is a row too, with ``error`` saying why; it meets no criterion.
The row's times split the run's cost: ``startup_s`` (processes, plant, handshake and
teardown), ``simulation_s`` (the station's control loop) and ``bookkeeping_s`` (inputs,
metrics, the row).
"""

from __future__ import annotations

import json
import os
import socket
import tempfile
import time
from pathlib import Path

from rover_hil import __version__
from rover_hil.host.control import make_controller
from rover_hil.scenarios import ScenarioError, load_scenario
from rover_hil.scenarios.run import RunError, run_scenario

from .in_process import run_in_process
from .metrics import TRUTH_METRICS, run_row_metrics
from .runs import RunSpec


def execute_run(run: RunSpec, link: str, criteria, campaign_seed: int,
                logs_dir: str | None = None) -> dict:
    """Run ``run`` over ``link``; its table row (`rover_hil.campaign.table`)."""
    started = time.time()
    clock = time.perf_counter()
    if logs_dir is None:
        with tempfile.TemporaryDirectory(prefix=f"rover-hil-run-{run.key}-") as folder:
            outcome = _run(run, link, Path(folder))
    else:
        folder = Path(logs_dir) / run.key
        folder.mkdir(parents=True, exist_ok=True)
        outcome = _run(run, link, folder)
    metrics, error, harness_s, simulation_s = outcome
    row = {"key": run.key, "seed": run.seed, "campaign_seed": campaign_seed,
           "replicate": run.replicate, "version": __version__, "link": link,
           "controller": run.controller, **dict(run.point), **metrics, "error": error}
    checks = {criterion.column: error is None and criterion.met(metrics) for criterion in criteria}
    row.update(checks)
    row["passed"] = error is None and all(checks.values())
    wall = time.perf_counter() - clock
    row.update(wall_time_s=wall, startup_s=max(0.0, harness_s - simulation_s),
               simulation_s=simulation_s, bookkeeping_s=max(0.0, wall - harness_s),
               started_at=started, host=socket.gethostname(), pid=os.getpid())
    return row


def _run(run: RunSpec, link: str, folder: Path) -> tuple[dict, str | None, float, float]:
    """(metrics, error or None, the harness's seconds, the control loop's seconds)."""
    empty = {name: float("nan") for name in TRUTH_METRICS}
    empty.update(watchdog_trips=0, board_faults=0, reply_timeouts=0, control_cycles=0,
                 stopped_by="error")
    scenario_path, model = run.write_inputs(folder)
    try:
        scenario = load_scenario(str(scenario_path))
        controller = make_controller(run.controller, run.settings)
    except (ScenarioError, ValueError) as exc:
        return empty, str(exc), 0.0, 0.0
    model_arg = str(model) if model is not None else None
    clock = time.perf_counter()
    try:
        if link == "none":
            summary, truth, stats = run_in_process(folder / "run", scenario, controller,
                                                   seed=run.seed, model=model_arg,
                                                   fault_is_error=False, force=True)
        else:
            summary, truth = run_scenario(folder / "run", scenario, controller, seed=run.seed,
                                          link=link, model=model_arg, fault_is_error=False,
                                          force=True)
            stats = json.loads((folder / "run" / "board-stats.json").read_text())
    except RunError as exc:
        return empty, str(exc), time.perf_counter() - clock, 0.0
    harness_s = time.perf_counter() - clock
    metrics = run_row_metrics(summary, truth, stats.get("board", {}))
    metrics["stopped_by"] = summary["stopped_by"]
    return metrics, None, harness_s, float(summary.get("wall_time_s", 0.0))


__all__ = ["execute_run"]
