"""The plant as its own OS process, behind the emulated boards.

    python -m rover_hil.plant [--terrain SPEC] [--suspension bogie|rigid] [--dt S]
        [--truth-log PATH] [--model MODEL.json] [--effects JSON]

``--terrain`` is a terrain spec: a JSON object (``{"kind": "slope", "angle_deg": 4.3}``,
see `rover_hil.plant.terrain`) or a short form (``flat``, ``slope:4.3:1.1``). The boards
start this process and talk to it over its stdin and stdout (`rover_hil.plant.channel`);
its stdin is its lifeline: when the boards exit, however they exit, the pipe closes and
the plant ends too.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys

from rover_hil import checks
from rover_hil.outputs import OutputError, open_stream

from .channel import PlantProtocolError
from .terrain import TerrainError, parse_terrain


def terrain_spec_argument(text: str) -> dict:
    """The spec of ``--terrain``: a JSON object or a short form; `TerrainError` if neither."""
    if text.lstrip().startswith("{"):
        try:
            return json.loads(text)
        except json.JSONDecodeError as exc:
            raise TerrainError(f"terrain spec {checks.shown(text)} is not valid JSON "
                               f"({exc.msg})") from None
        except (RecursionError, ValueError):  # nested too deep; an integer too long
            raise TerrainError(f"terrain spec {checks.shown(text)} is not a terrain "
                               "(its JSON nests too deeply or holds too long a number)") from None
    return parse_terrain(text)


def _effects_argument(text: str) -> tuple:
    from .effects import RoverEffectError

    try:
        pairs = json.loads(text)
        return tuple((str(name), tuple(values)) for name, values in pairs)
    except (json.JSONDecodeError, TypeError, ValueError, RecursionError):
        raise RoverEffectError(f"--effects {checks.shown(text)} is not a JSON list of "
                               "[name, [values]]") from None


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m rover_hil.plant",
                                     description="The rover plant, served over stdin/stdout.")
    parser.add_argument("--terrain", default="flat", help="terrain spec: JSON or a short form")
    parser.add_argument("--suspension", default="bogie", choices=("bogie", "rigid"))
    parser.add_argument("--dt", type=float, default=1e-3, help="plant step, s")
    parser.add_argument("--truth-log", default=None, help="ground-truth CSV file")
    parser.add_argument("--model", default=None,
                        help="wheel model (model.json from rover-hil discrepancy --out)")
    parser.add_argument("--effects", default="[]",
                        help='rover effects, JSON [["motor_friction", [0.2, 0.0]], ...]')
    args = parser.parse_args(argv)
    # Ctrl-C in a terminal reaches the whole process group: the boards stop the plant
    # themselves (end of file on stdin), so the plant must outlive the signal to flush.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    in_fd, out_fd = sys.stdin.fileno(), sys.stdout.fileno()
    # Nothing else may write to the channel: stray prints would corrupt it.
    sys.stdout = sys.stderr
    from rover_hil.wheel.errors import ModelFileError

    from .build import build_rover, load_plant_model
    from .effects import RoverEffectError
    from .server import PlantServer, serve

    if not 1e-5 <= args.dt <= 0.1:
        print(f"plant: --dt {args.dt} s is outside [1e-5, 0.1]", file=sys.stderr)
        return 2
    try:
        model = None if args.model is None else load_plant_model(args.model)
        rover_effects = _effects_argument(args.effects)
        rover = build_rover(terrain_spec_argument(args.terrain), args.suspension, args.dt, model,
                            rover_effects)
    except (ModelFileError, TerrainError, RoverEffectError, ValueError) as exc:
        print(f"plant: {exc}", file=sys.stderr)
        return 2
    truth = None
    try:
        if args.truth_log:
            # Checked (and --force given) by whoever started the plant: truncated here,
            # never written through a symbolic link.
            truth = open_stream(args.truth_log, "truth log", force=True, buffering=1 << 16)
        serve(PlantServer(rover, truth), in_fd, out_fd)
    except (OSError, OutputError, PlantProtocolError) as exc:
        print(f"plant: {exc}", file=sys.stderr)
        return 1
    finally:
        if truth is not None:
            truth.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
