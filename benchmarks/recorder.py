"""What writing the log costs the host: rows per second through `Recorder`, with the
per-control-period flush to the operating system (what the station does, so that a host
killed outright loses at most one period's rows) and without it.

    python benchmarks/recorder.py [--cycles N] [--repeat R]

Each control period is two rows (a TELEMETRY received, a SET_DUTY sent) and one `flush`,
as in the station's loop, into a real file with the station's 64 KB buffer. Run by hand.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

from protocol import MESSAGES, decode, encode
from rover_hil.host.recorder import Recorder


class _NoFlush:
    """A file whose ``flush`` does nothing: the rows wait in its buffer, as before."""

    def __init__(self, stream):
        self.write = stream.write

    def flush(self) -> None:
        pass


def rows_per_s(cycles: int, flush: bool) -> float:
    telemetry = decode(encode("TELEMETRY", {f.name: 0 for f in MESSAGES["TELEMETRY"].fields}, 1))
    duty = decode(encode("SET_DUTY", {f.name: 0 for f in MESSAGES["SET_DUTY"].fields}, 1))
    with tempfile.NamedTemporaryFile("w", delete=False, buffering=1 << 16) as stream:
        recorder = Recorder(stream if flush else _NoFlush(stream))
        start = time.perf_counter()
        for _ in range(cycles):
            recorder.received([(0.0, telemetry)])
            recorder.sent(duty, 0.0)
            recorder.flush()
        elapsed = time.perf_counter() - start
    os.unlink(stream.name)
    return 2 * cycles / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", type=int, default=20_000)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    without = max(rows_per_s(args.cycles, False) for _ in range(args.repeat))
    with_flush = max(rows_per_s(args.cycles, True) for _ in range(args.repeat))
    per_period_us = (2 / with_flush - 2 / without) * 1e6
    print(f"rows/s without the per-period flush: {without:,.0f}")
    print(f"rows/s with it:                      {with_flush:,.0f}")
    print(f"cost per control period:             {per_period_us:.1f} µs")


if __name__ == "__main__":
    main()
