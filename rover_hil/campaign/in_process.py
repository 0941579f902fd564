"""One scenario with boards, plant and host station in this process (software in the loop).

The same code as the real harness (`rover_hil.scenarios.run.run_scenario`), minus the
processes: the boards' `firmware_sim.emulator.Emulator` runs in a thread on one end of an
in-memory cable (`rover_hil.link.memory`), the station (`rover_hil.host.session.
run_station`) on the other, and the plant is `rover_hil.plant.server.InProcessPlant`: the
plant process's server, fed the same request and response bytes as over its pipes. The
boards are configured as ``rover-hil emulate --lockstep --no-pace`` configures them, the
same seed gives the same sensor noise and fault draws, and so a run gives the same
``truth.csv`` and ``link.csv`` (but its wall times) as over a pty. Faults that act on the
wall clock (``latency``, ``disconnect``, the watchdog) are the exception, there as over a
pty. Nothing polls: each side waits on the cable's condition variable.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from pathlib import Path

from firmware_sim.config import BoardConfig
from firmware_sim.emulator import Emulator
from firmware_sim.faults import BoardFaults
from rover_hil.host.session import SessionError, run_station
from rover_hil.link.memory import memory_ports
from rover_hil.link.serial import SerialLink
from rover_hil.outputs import OutputError, open_stream, prepare_folder
from rover_hil.plant.build import build_rover, load_plant_model
from rover_hil.plant.server import InProcessPlant
from rover_hil.scenarios.run import RunError

BAUD = 115_200  # what the link fault injectors assume, as emulate's default


@dataclass
class _CableEnd:
    """A `rover_hil.host.session.LinkSpec` for the host's end of the in-memory cable."""

    port: object
    kind: str = "serial"

    def open(self) -> SerialLink:
        return SerialLink(self.port)


def _boards_loop(emulator: Emulator, failed: list) -> None:
    try:
        emulator.run()
    except Exception as exc:  # the host then times out; the run says why
        failed.append(exc)


def run_in_process(out_dir: Path, scenario, controller, *, seed: int,
                   model: str | None = None, fault_is_error: bool = True,
                   force: bool = False) -> tuple[dict, object, dict]:
    """``controller`` on ``scenario`` in lockstep, in this process. Writes ``link.csv`` and
    ``truth.csv`` into ``out_dir``; returns the station's summary (truth metrics under
    ``truth``), the ground truth and the boards' statistics (``emulate --stats-file``'s)."""
    from rover_hil.reports.traction import load_truth, run_metrics

    try:
        prepare_folder(out_dir, "run folder", force=force)
        truth_stream = open_stream(out_dir / "truth.csv", "truth log", force=force,
                                   buffering=1 << 16)
    except OutputError as exc:
        raise RunError(str(exc)) from None
    host_end, boards_end = memory_ports()
    faults = BoardFaults(scenario.faults, seed=seed)
    boards_link = SerialLink(boards_end, drop_on_timeout=True)
    boards_link.port = faults.wrap_port(boards_link.port, "serial", BAUD)
    try:
        # The scenario's rover effects, as `emulate --scenario` gives its plant.
        effects = tuple(getattr(scenario, "rover_effects", ()))
        rover = build_rover(scenario.terrain, "bogie", 1e-3,
                            load_plant_model(model) if model else None,
                            **({"rover_effects": effects} if effects else {}))
        plant = InProcessPlant(rover, truth_stream)
        emulator = Emulator(boards_link, BoardConfig(time_mode="lockstep", seed=seed), plant,
                            faults=faults)
        failed: list[BaseException] = []
        boards = threading.Thread(target=_boards_loop, args=(emulator, failed), name="boards",
                                  daemon=True)
        boards.start()
        try:
            summary = run_station(_CableEnd(host_end), controller=controller,
                                  duration_s=scenario.duration_s, log_path=out_dir / "link.csv",
                                  force=force)
        except SessionError as exc:
            raise RunError(str(exc)) from None
        finally:
            emulator.stop_requested = True
            boards.join()
            if faults:
                faults.finish(time.monotonic())
            stats = emulator.stats()
            boards_link.close()
            plant.close()
    finally:
        truth_stream.close()
    if failed:
        raise RunError(f"the boards stopped: {failed[0]}")
    if fault_is_error and summary["stopped_by"].startswith("fault"):
        raise RunError(f"the board reported a fault ({summary['fault']['fault_flags']})")
    truth = load_truth(out_dir / "truth.csv")
    summary["truth"] = run_metrics(truth)
    return summary, truth, stats


__all__ = ["run_in_process"]
