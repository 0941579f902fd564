"""One scenario over the real harness: the emulated boards and their plant in a child
process (``python -m rover_hil emulate``), the host station in this one, over a pty (or
an emulated SLCAN adapter), in lockstep.

`start_emulator` starts the boards and waits for their ready file, `stop_emulator` stops
them and checks that their plant went with them, `run_scenario` does one controller on one
scenario and adds the ground truth's metrics to the station's summary. Errors are
`RunError`, one sentence each. The emulator dies with this process, however it ends
(`rover_hil.link.lifeline.die_with_parent`), and takes its plant with it. A stop signal
(``stops``, `rover_hil.host.shutdown`) ends the run cleanly; its summary then says
``stopped_by: interrupted`` and no truth metrics are computed from the cut-short run.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
from pathlib import Path

from rover_hil.host.session import SessionError, link_from_ready, run_station, wait_for_ready_file
from rover_hil.link.can_config import CanConfig
from rover_hil.link.lifeline import die_with_parent, process_gone
from rover_hil.outputs import OutputError, prepare_folder, write_atomically

START_TIMEOUT_S = 300.0  # the first start on a machine compiles the plant


class RunError(Exception):
    """A run that could not start or finish; one sentence for the user."""


def start_emulator(out_dir: Path, *, terrain: str, seed: int, pace: bool = False,
                   lockstep: bool = True, extra: tuple[str, ...] = (),
                   timeout_s: float = START_TIMEOUT_S, link: str = "serial"):
    """Start ``rover-hil emulate`` on a new pty (serial) or with an emulated SLCAN adapter
    on one (CAN), its logs and truth in ``out_dir``; wait until it is ready. Returns the
    process and its ready file's contents."""
    ready = out_dir / "emulator-ready.json"
    with contextlib.suppress(FileNotFoundError):
        ready.unlink()
    where = ["--pty"] if link == "serial" else ["--link", "can"]
    command = [sys.executable, "-m", "rover_hil", "emulate", *where,
               "--pace" if pace else "--no-pace", "--lockstep" if lockstep else "--realtime",
               "--scenario", terrain, "--seed", str(seed), "--truth-log", str(out_dir / "truth.csv"),
               "--ready-file", str(ready), "--stats-file", str(out_dir / "board-stats.json"), *extra]
    with open(out_dir / "emulator.log", "w") as console:
        process = subprocess.Popen(command, stdout=console, stderr=subprocess.STDOUT,
                                   stdin=subprocess.DEVNULL, preexec_fn=die_with_parent())

    def gone() -> str | None:
        if process.poll() is None:
            return None
        lines = (out_dir / "emulator.log").read_text().strip().splitlines()
        return f"the emulator exited during start-up: {lines[-1] if lines else 'no message'}"

    try:
        return process, wait_for_ready_file(ready, timeout_s, gone)
    except SessionError as exc:
        stop_emulator(process, None)
        raise RunError(str(exc)) from None
    except KeyboardInterrupt:  # a stop signal while it starts: it stops too
        stop_emulator(process, None)
        raise


def stop_emulator(process, info: dict | None, timeout_s: float = 15.0) -> list[int]:
    """SIGTERM the emulator, reap it, and return the pids still alive (should be none)."""
    if process.poll() is None:
        process.send_signal(signal.SIGTERM)
        try:
            process.wait(timeout_s)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
    left = []
    if info is not None and not process_gone(info["plant_pid"]):
        left.append(info["plant_pid"])
        with contextlib.suppress(ProcessLookupError):
            os.kill(info["plant_pid"], signal.SIGKILL)
    return left


def run_scenario(out_dir: Path, scenario, controller, *, seed: int, pace: bool = False,
                 link: str = "serial", progress=None, stops=None,
                 force: bool = False, model: str | None = None,
                 fault_is_error: bool = True) -> tuple[dict, dict | None]:
    """``controller`` on ``scenario``: boards and station in separate processes, in lockstep.
    Writes ``link.csv``, ``truth.csv`` (and ``can.log`` over CAN) into ``out_dir``; returns
    the station's summary, with the truth metrics under ``truth``, and the ground truth
    (`rover_hil.reports.traction.load_truth`); an interrupted run's summary only, and
    None. A non-empty ``out_dir`` (an earlier run) is refused unless ``force``. ``model``: the
    plant's wheel model file (``emulate --model``). A run the boards stopped with a FAULT
    is a `RunError` unless not ``fault_is_error`` (a campaign's failing run, measured)."""
    from rover_hil.reports.traction import load_truth, run_metrics

    try:
        prepare_folder(out_dir, "run folder", force=force)
    except OutputError as exc:
        raise RunError(str(exc)) from None
    process, info = start_emulator(out_dir, terrain=scenario.source_arg, seed=seed, pace=pace,
                                   link=link, extra=(("--force",) if force else ())
                                   + (("--model", str(model)) if model else ()))
    try:
        can = CanConfig(log=str(out_dir / "can.log")) if link == "can" else None
        summary = run_station(link_from_ready(info, can=can), controller=controller,
                              duration_s=scenario.duration_s, log_path=out_dir / "link.csv",
                              progress=progress, stops=stops, force=force)
    except SessionError as exc:
        raise RunError(str(exc)) from None
    finally:
        orphans = stop_emulator(process, info)
    if orphans:
        raise RunError(f"the plant process {orphans} outlived the emulator (killed now)")
    if fault_is_error and summary["stopped_by"].startswith("fault"):
        raise RunError(f"the board reported a fault ({summary['fault']['fault_flags']})")
    if summary["stopped_by"] == "interrupted":
        return summary, None
    truth = load_truth(out_dir / "truth.csv")
    summary["truth"] = run_metrics(truth)
    return summary, truth


def with_hidden(scenario, out_dir: Path, *, rover_effects=(), faults=(), duration_s=None):
    """``scenario`` with rover effects (``(name, values)``) and faults (fault specs as
    `rover_hil.fault_catalog` tables) added, as a TOML file in ``out_dir`` that the
    emulator reads: how a log with an effect the host does not know of is recorded through
    the real harness. Returns the new scenario."""
    from rover_hil.scenarios import load_scenario

    from .toml_text import toml_text

    effects = {**dict(scenario.rover_effects), **dict(rover_effects)}
    text = toml_text({
        "name": f"{scenario.name}-hidden",
        "duration_s": float(duration_s or scenario.duration_s),
        "seed": scenario.seed, "terrain": scenario.terrain, "speed": scenario.speed,
        "slip": scenario.slip,
        "effects": {name: list(values) for name, values in effects.items()},
        "faults": [*({"kind": f.kind, **dict(f.params), "start_s": f.start_s,
                      **({} if f.duration_s is None else {"duration_s": f.duration_s})}
                     for f in scenario.faults), *faults],
    })
    out_dir.mkdir(parents=True, exist_ok=True)
    path = write_atomically(out_dir / "scenario.toml", text, "scenario")
    return load_scenario(str(path))


__all__ = ["RunError", "process_gone", "run_scenario", "start_emulator", "stop_emulator",
           "with_hidden"]
