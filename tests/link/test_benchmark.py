"""The link benchmark still runs (a smoke test: no timing is asserted)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

BENCHMARK = Path(__file__).resolve().parents[2] / "benchmarks" / "link.py"


def test_link_benchmark_runs_and_reports_json():
    result = subprocess.run([sys.executable, str(BENCHMARK), "--quick", "--repeat", "1", "--json"],
                            capture_output=True, text=True, timeout=600, stdin=subprocess.DEVNULL)
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert report["link_budget_115200"]["telemetry_wire_bytes"] == 87
    assert report["paced_lockstep_exchanges_per_s"] > 0
    assert report["paced_lockstep_median_fraction_of_wire"] > 0
    assert report["unpaced_lockstep_cycles"] == 50  # 0.5 s of 10 ms periods
    assert report["unpaced_lockstep_cycles_per_s"] > 0 and report["end_to_end_wall_s"] > 0
    floor = report["floor"]  # the same processes doing nothing: the machine's own limit
    assert floor["unpaced_exchanges_per_s"] > 0 and 0 < floor["paced_median_fraction_of_wire"] <= 1.01
