"""Re-record the plant's bit-for-bit reference, tests/plant/data/rover_bits.json.

    python tools/record_plant_reference.py "why the numbers move"

Only for a change meant to move the plant's numbers (a new physics term, a reordered
sum): the test that holds the plant to this file fails on any other. The other reference,
rover_physics.json, holds the physics to 1e-10 on any platform and is never re-recorded:
a re-recording here cannot drift from it unnoticed. The file notes the platform (numpy,
numba, machine), the commit and the reason.
"""

from __future__ import annotations

import json
import platform
import subprocess
import sys
from pathlib import Path

import numba
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.plant.test_model_effects import BITS, reference_runs  # noqa: E402


def main(argv: list[str]) -> int:
    if len(argv) != 1 or not argv[0].strip():
        print(__doc__.strip().splitlines()[2].strip(), file=sys.stderr)
        return 2
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                            text=True, cwd=ROOT).stdout.strip() or "unknown"
    BITS.write_text(json.dumps({
        "recorded_with": {"machine": platform.machine(), "python": platform.python_version(),
                          "numpy": np.__version__, "numba": numba.__version__,
                          "code": f"git {commit}: {argv[0]}"},
        **reference_runs()}) + "\n")
    print(f"wrote {BITS}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
