"""A Dask preload for the embedded cluster's workers: Ctrl-C in a terminal reaches the
whole process group, but only the ``rover-hil campaign`` process acts on it (it writes
the finished runs and closes the cluster, which stops its workers); a worker that took
the signal itself would die with a traceback mid-run."""

from __future__ import annotations

import signal


def dask_setup(worker) -> None:  # noqa: ARG001 - the preload hook's signature
    signal.signal(signal.SIGINT, signal.SIG_IGN)
