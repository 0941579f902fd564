"""The results table: Parquet part files written as runs finish, read back as one table.

A campaign's folder holds ``results/part-*.parquet``; each part is a batch of finished
runs' rows, written whole to a temporary name and renamed into place
(`rover_hil.outputs.atomic_path`), so a Ctrl-C, a crash or a lost worker loses no run
that was written and leaves no half part. `read_table` merges the parts and keeps one
row per key: a row without an error wins over one with an error (an errored run is done
again by ``--resume``), then the later one. `PartWriter` never writes a key twice.
"""

from __future__ import annotations

import os
import threading
import time
import uuid
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from rover_hil.outputs import OutputError, atomic_path

PARTS = "results"


def parts_folder(out_dir: Path) -> Path:
    return Path(out_dir) / PARTS


def _part_paths(out_dir: Path) -> list[Path]:
    folder = parts_folder(out_dir)
    return sorted(folder.glob("part-*.parquet")) if folder.is_dir() else []


def read_rows(out_dir: Path) -> list[dict]:
    """Every row of every part, in the order the parts were written."""
    rows: list[dict] = []
    for path in _part_paths(out_dir):
        try:
            rows += pq.read_table(path).to_pylist()
        except (OSError, pa.ArrowInvalid) as exc:
            raise OutputError(f"cannot read the results part {path}: {exc}") from None
    return rows


def merged(rows: list[dict]) -> list[dict]:
    """One row per key: one without an error over one with, then the last written."""
    best: dict[str, dict] = {}
    for row in rows:
        old = best.get(row["key"])
        if old is None or old.get("error") is not None or row.get("error") is None:
            best[row["key"]] = row
    return list(best.values())


def table_of(rows: list[dict]) -> pa.Table:
    """``rows`` as a table with every column any of them has (null where a row has none):
    a run that could not run has no metrics, say."""
    columns = dict.fromkeys(name for row in rows for name in row)
    return pa.table({name: [row.get(name) for row in rows] for name in columns})


def read_table(out_dir: Path) -> pa.Table | None:
    """The campaign's table (one row per run), or None if no run has been written."""
    rows = merged(read_rows(out_dir))
    return table_of(rows) if rows else None


class PartWriter:
    """Writes rows to new parts: at once when the last part is ``every_s`` old, else once
    ``batch`` rows wait or ``every_s`` has passed since the last part (a thread of its
    own waits for that, in the kernel), and whatever waits at `close`. So no finished row
    waits more than ``every_s`` to be written; slow runs get a part each, fast ones a part
    per ``batch`` rows or per ``every_s``."""

    def __init__(self, out_dir: Path, *, batch: int = 64, every_s: float = 2.0,
                 written: set[str] | None = None):
        self.folder = parts_folder(out_dir)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.batch, self.every_s = batch, every_s
        self.pending: list[dict] = []
        # Keys not to write: those done earlier (without an error) and every one written here.
        self.written = set(written or ())
        self.rows_written = 0
        self.parts_written = 0
        self.write_s = 0.0  # time spent writing parts
        self._last_flush = -float("inf")
        self._lock = threading.Condition()
        self._closed = False
        self._failure: OutputError | None = None  # of the thread's last write
        self._thread = threading.Thread(target=self._flush_when_due, name="parts", daemon=True)
        self._thread.start()

    def add(self, row: dict) -> bool:
        """Queue ``row``; False (and nothing queued) if its key is already written."""
        with self._lock:
            self._raise_failure()
            if row["key"] in self.written or any(r["key"] == row["key"] for r in self.pending):
                return False
            self.pending.append(row)
            if len(self.pending) >= self.batch or time.monotonic() - self._last_flush >= self.every_s:
                self.flush()
            else:
                self._lock.notify()
            return True

    def _flush_when_due(self) -> None:
        with self._lock:
            while not self._closed:
                due = self._last_flush + self.every_s - time.monotonic()
                if not self.pending or due > 0:
                    self._lock.wait(due if self.pending else None)
                    continue
                try:
                    self.flush()
                except OutputError as exc:  # said by the next add or close
                    self._failure = exc
                    self._lock.wait()

    def _raise_failure(self) -> None:
        if self._failure is not None:
            failure, self._failure = self._failure, None
            raise failure

    def flush(self) -> None:
        with self._lock:
            if not self.pending:
                return
            clock = time.perf_counter()
            name = f"part-{time.time_ns():020d}-{os.getpid()}-{uuid.uuid4().hex[:8]}.parquet"
            with atomic_path(self.folder / name, "results part") as temporary:
                pq.write_table(table_of(self.pending), temporary)
            self.written.update(row["key"] for row in self.pending)
            self.rows_written += len(self.pending)
            self.parts_written += 1
            self.pending = []
            self.write_s += time.perf_counter() - clock
            self._last_flush = time.monotonic()

    def close(self) -> None:
        """Write what waits and stop the thread."""
        with self._lock:
            self._closed = True
            self._lock.notify()
        self._thread.join()
        self._raise_failure()
        self.flush()


__all__ = ["PARTS", "PartWriter", "merged", "parts_folder", "read_rows", "read_table", "table_of"]
