"""The ``vcan`` marker and the ``vcan_runner`` fixture.

Tests marked ``vcan`` need a Linux kernel with vcan. Where this machine has a ``vcan0``
(``sudo modprobe vcan && sudo ip link add vcan0 type vcan && sudo ip link set up vcan0``) they
run natively; elsewhere in a QEMU (TCG) guest built from Debian packages (tools/vcan_vm/vm.py).
They fail, not skip, when neither is possible: CI must run them. ROVER_HIL_SKIP_VCAN=1 skips
them on purpose; ROVER_HIL_VCAN=vm|native forces where they run.

The runner is a command-line tool outside any package: this conftest puts its folder on
``sys.path``, so that it and the test modules here import it as ``vm``.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

VM_DIR = Path(__file__).resolve().parents[2] / "tools" / "vcan_vm"
if str(VM_DIR) not in sys.path:
    sys.path.insert(0, str(VM_DIR))

from vm import QEMU_APT_PACKAGE, VcanRunner, VcanVMError  # noqa: E402

SKIP_VARIABLE = "ROVER_HIL_SKIP_VCAN"


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers",
        "vcan: needs Linux vcan: runs natively where vcan0 exists, else in a QEMU guest "
        f"({SKIP_VARIABLE}=1 skips)",
    )


@pytest.fixture(scope="session")
def vcan_runner() -> VcanRunner:
    """Runs shell commands where vcan0 exists: ``vcan_runner(command, timeout_s)`` for one,
    ``vcan_runner.batch(jobs, run_dir)`` for several in one boot (a boot costs ~5-10 s)."""
    if os.environ.get(SKIP_VARIABLE) == "1":
        pytest.skip(f"{SKIP_VARIABLE}=1: the tests that need a kernel with vcan are skipped")
    try:
        return VcanRunner.from_environment()
    except VcanVMError as exc:
        problem = str(exc)
    # Outside the except block, so that the report is this message and not a chained traceback.
    pytest.fail(
        f"{problem}\n\nThese tests need a Linux kernel with vcan, and this machine's has none. Either\n"
        f"  install QEMU (apt-get install {QEMU_APT_PACKAGE}) so that they boot one, or\n"
        "  create vcan0: sudo modprobe vcan && sudo ip link add vcan0 type vcan "
        "&& sudo ip link set up vcan0,\n"
        f"or set {SKIP_VARIABLE}=1 to skip them.",
        pytrace=False,
    )
