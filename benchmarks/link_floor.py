"""The machine's floor under `benchmarks/link.py`: the same three processes, no work.

    python benchmarks/link_floor.py [--seconds S] [--json]

A host, a board and a plant process pass messages of the harness's sizes the way the
harness does — the host and the board over a raw pty (SET_DUTY 28 bytes down, TELEMETRY
87 bytes up), the board and the plant over pipes (one plant request per control period
and its response) — and do nothing else. Each waits in the kernel (select, blocking
reads), as the harness does. What they reach is what any Python emulator and host reach
on this machine, with this kernel and this hypervisor, so `link.py` prints its figures as
ratios of these:

- unpaced: exchanges per second, one request/response at a time, and the CPU time the
  three processes spend per exchange (the cost of the hand-overs themselves);
- paced at 115200 baud: the board waits, as the boards' paced link does, for the
  command's last byte (28 byte times after it read the first), answers a firmware
  response time later in two writes (64 bytes, then the rest, at the times the wire would
  have carried them); the host answers each TELEMETRY at once. The exchange rate against
  the wire's, over the run and from the median exchange.
"""

from __future__ import annotations

import argparse
import json
import os
import select
import statistics
import subprocess
import sys
import time
import tty
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from firmware_sim.config import BoardConfig  # noqa: E402
from protocol import link_budget  # noqa: E402
from protocol.budget import UART_8N1_BITS_PER_BYTE  # noqa: E402
from rover_hil.plant.channel import REQUEST, RESPONSE_SIZE, SEGMENT  # noqa: E402

BAUD = 115_200
budget = link_budget(BAUD)
SET_DUTY_BYTES, TELEMETRY_BYTES = budget.set_duty_wire_bytes, budget.telemetry_wire_bytes
PLANT_REQUEST_BYTES = REQUEST.size + SEGMENT.size  # a period whose duties do not slew

# The board and the plant: run with ``python -c``, descriptors passed by number.
_PLANT = """
import os, sys
request, response = int(sys.argv[1]), int(sys.argv[2])
fd_in, fd_out = int(sys.argv[3]), int(sys.argv[4])
reply = bytes(response)
while True:
    got = b""
    while len(got) < request:
        more = os.read(fd_in, request - len(got))
        if not more:
            sys.exit(0)
        got += more
    os.write(fd_out, reply)
"""

_BOARD = """
import os, select, sys, time
(pty_fd, to_plant, from_plant, command, telemetry, request, response) = map(int, sys.argv[1:8])
byte_s, response_s, chunk = float(sys.argv[8]), float(sys.argv[9]), 64
paced = byte_s > 0
answer, ask = bytes(telemetry), bytes(request)

def wait_until(deadline):
    while (left := deadline - time.monotonic()) > 0:
        select.select([], [], [], left)

def read(fd, size):
    select.select([fd], [], [])
    data = os.read(fd, size)
    if not data:
        sys.exit(0)
    return data

while True:
    got, first_read = 0, None
    while got < command:
        got += len(read(pty_fd, 4096))
        first_read = first_read or time.monotonic()
    if paced:
        wait_until(first_read + command * byte_s)  # the command's last byte is in
        start = first_read + command * byte_s + response_s
    os.write(to_plant, ask)
    back = 0
    while back < response:
        back += len(read(from_plant, response - back))
    if paced:
        wait_until(start + chunk * byte_s)
        os.write(pty_fd, answer[:chunk])
        wait_until(start + telemetry * byte_s)
        os.write(pty_fd, answer[chunk:])
    else:
        os.write(pty_fd, answer)
"""


def _python(code: str, *args, pass_fds=()) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", code, *map(str, args)], pass_fds=pass_fds,
                            stdin=subprocess.DEVNULL)


def _read(fd: int, size: int, timeout_s: float) -> bytes:
    ready, _, _ = select.select([fd], [], [], timeout_s)
    return os.read(fd, size) if ready else b""


def cpu_seconds(pid: int) -> float:
    """User + system CPU time a process has used so far (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(") ", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def exchanges(seconds: float, paced: bool) -> dict:
    """Run the bare chain for ``seconds``; the exchange rate, overall and from the median,
    and the CPU time of the three processes per exchange."""
    master, slave = os.openpty()
    tty.setraw(slave)
    plant_in_r, plant_in_w = os.pipe()
    plant_out_r, plant_out_w = os.pipe()
    byte_s = UART_8N1_BITS_PER_BYTE / BAUD if paced else 0.0
    plant = _python(_PLANT, PLANT_REQUEST_BYTES, RESPONSE_SIZE, plant_in_r, plant_out_w,
                    pass_fds=(plant_in_r, plant_out_w))
    board = _python(_BOARD, master, plant_in_w, plant_out_r, SET_DUTY_BYTES, TELEMETRY_BYTES,
                    PLANT_REQUEST_BYTES, RESPONSE_SIZE, byte_s, BoardConfig.response_time_s,
                    pass_fds=(master, plant_in_w, plant_out_r))
    for fd in (master, plant_in_r, plant_in_w, plant_out_r, plant_out_w):
        os.close(fd)
    command = bytes(SET_DUTY_BYTES)
    sent = []
    cpu_start = 0.0
    try:
        # Warm-up exchanges (the children's imports), then the measured run.
        for measuring in (False, True):
            if measuring:
                cpu_start = (time.process_time() + cpu_seconds(board.pid)
                             + cpu_seconds(plant.pid))
            end = time.monotonic() + (seconds if measuring else 0.3)
            while time.monotonic() < end:
                if measuring:
                    sent.append(time.monotonic())
                os.write(slave, command)
                got = 0
                while got < TELEMETRY_BYTES:
                    data = _read(slave, 4096, 5.0)
                    if not data:
                        raise SystemExit("the bare board stopped answering")
                    got += len(data)
            if measuring:
                sent.append(time.monotonic())
        cpu = time.process_time() + cpu_seconds(board.pid) + cpu_seconds(plant.pid) - cpu_start
    finally:
        for child in (board, plant):
            child.kill()
            child.wait()
        os.close(slave)
    periods = [b - a for a, b in zip(sent, sent[1:], strict=False)]
    return {"exchanges_per_s": len(periods) / (sent[-1] - sent[0]),
            "median_exchanges_per_s": 1.0 / statistics.median(periods),
            "cpu_us_per_exchange": cpu / len(periods) * 1e6}


def floor(seconds: float) -> dict:
    unpaced, paced = exchanges(seconds, paced=False), exchanges(seconds, paced=True)
    wire = budget.lockstep_exchanges_per_s
    return {"unpaced_exchanges_per_s": unpaced["exchanges_per_s"],
            "unpaced_cpu_us_per_exchange": unpaced["cpu_us_per_exchange"],
            "paced_fraction_of_wire": paced["exchanges_per_s"] / wire,
            "paced_median_fraction_of_wire": paced["median_exchanges_per_s"] / wire}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    result = floor(args.seconds)
    if args.json:
        print(json.dumps(result))
        return
    print(f"bare three-process chain, unpaced: {result['unpaced_exchanges_per_s']:.0f} exchanges/s, "
          f"{result['unpaced_cpu_us_per_exchange']:.0f} µs of CPU per exchange (three processes)")
    print(f"bare chain paced at {BAUD} baud: {result['paced_fraction_of_wire']:.3f} of the wire "
          f"over the run, {result['paced_median_fraction_of_wire']:.3f} per exchange (median)")


if __name__ == "__main__":
    main()
