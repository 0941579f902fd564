"""Writing output files safely: one set of rules for every file and folder rover-hil writes.

- A file written whole (a plot, a CSV table, a JSON summary, a ready file) is written to a
  temporary file in the same folder and renamed over the target (`os.replace`), so that a
  reader sees the old file or the new one, never half of one, and a crash leaves no
  partial result under the real name (`write_atomically`, `atomic_path`).
- A log written as a stream while a run goes on (``drive --log``, the plant's truth log)
  cannot be renamed into place at the end without losing it on a crash: it is opened
  under its own name, and an existing file is refused unless the caller says ``force``
  (`open_stream`).
- Nothing is written through a symbolic link: a link where an output goes is refused (it
  may point anywhere, e.g. at a file the user never meant to replace).
- A run folder (``demo --out``, ``paper --out``, ``discrepancy --out``) that exists and is
  not empty holds an earlier run: it is refused unless ``--force`` (`prepare_folder`).

Every refusal is an `OutputError` with one sentence naming the path (and the flag).
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_UMASK = _umask()  # once, at import: a temporary file gets the mode a new file would


class OutputError(Exception):
    """An output that cannot or must not be written; one sentence for the user."""


def _reason(exc: OSError) -> str:
    return exc.strerror or str(exc)


def check_target(path: Path | str, what: str = "output") -> Path:
    """``path`` as a `Path` if a file may be written there: its folder exists and it is
    not a symbolic link or a folder. Raises `OutputError` otherwise."""
    path = Path(path)
    if path.is_symlink():
        raise OutputError(f"will not write the {what} {path}: it is a symbolic link")
    folder = path.parent
    if not folder.is_dir():
        raise OutputError(f"cannot write the {what} {path}: folder {folder} does not exist")
    if path.is_dir():
        raise OutputError(f"cannot write the {what} {path}: it is a folder")
    return path


@contextlib.contextmanager
def atomic_path(path: Path | str, what: str = "output") -> Iterator[Path]:
    """A temporary path beside ``path`` with the same suffix (so that writers which pick
    their format from it, like matplotlib's ``savefig``, still do); when the block ends
    without an exception it replaces ``path``, else it is removed."""
    target = check_target(path, what)
    try:
        handle, name = tempfile.mkstemp(dir=target.parent, prefix=f".{target.stem}.",
                                        suffix=target.suffix or ".tmp")
    except OSError as exc:
        raise OutputError(f"cannot write the {what} {target}: {_reason(exc)}") from None
    os.close(handle)
    temporary = Path(name)
    try:
        yield temporary
        try:
            os.chmod(temporary, 0o666 & ~_UMASK)
            os.replace(temporary, target)
        except OSError as exc:
            raise OutputError(f"cannot write the {what} {target}: {_reason(exc)}") from None
    finally:
        with contextlib.suppress(FileNotFoundError):
            temporary.unlink()


def write_atomically(path: Path | str, data: str | bytes, what: str = "output") -> Path:
    """Write ``data`` (text as UTF-8) to ``path`` atomically; returns the path."""
    with atomic_path(path, what) as temporary:
        try:
            if isinstance(data, bytes):
                temporary.write_bytes(data)
            else:
                temporary.write_text(data, encoding="utf-8")
        except OSError as exc:
            raise OutputError(f"cannot write the {what} {path}: {_reason(exc)}") from None
    return Path(path)


def check_stream_target(path: Path | str, what: str = "log", *, force: bool = False,
                        flag: str = "--force") -> Path:
    """The checks `open_stream` makes, for a process that checks a log before another one
    opens it (the emulator, for its plant's truth log)."""
    target = check_target(path, what)
    if target.exists() and not force:
        raise OutputError(f"the {what} {target} already exists: use {flag} to overwrite it")
    return target


def open_stream(path: Path | str, what: str = "log", *, force: bool = False,
                flag: str = "--force", buffering: int = -1):
    """A text file opened for a stream of rows under its own name (not atomic: what was
    written before a crash stays). Refuses a symbolic link, and an existing file unless
    ``force`` (then it is truncated); ``flag`` is named in the refusal."""
    target = check_stream_target(path, what, force=force, flag=flag)
    flags = os.O_WRONLY | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0)
    flags |= os.O_TRUNC if force else os.O_EXCL
    try:
        # open() with an opener keeps the path as the stream's name (os.fdopen would not).
        return open(target, "w", newline="", buffering=buffering, encoding="utf-8",  # noqa: SIM115
                    opener=lambda name, _: os.open(name, flags, 0o666))
    except FileExistsError:
        raise OutputError(f"the {what} {target} already exists: use {flag} to overwrite it") from None
    except OSError as exc:
        if target.is_symlink():  # appeared meanwhile: O_NOFOLLOW refused it (ELOOP)
            raise OutputError(f"will not write the {what} {target}: it is a symbolic link") from None
        raise OutputError(f"cannot write the {what} {target}: {_reason(exc)}") from None


def check_folder(folder: Path | str, what: str = "output folder", *, force: bool = False,
                 flag: str = "--force") -> Path:
    """The checks `prepare_folder` makes, without creating anything: for a command that
    checks where its results go before long work and writes them only at the end. The
    nearest existing ancestor is probed by creating and removing a temporary folder in it,
    since permission bits do not tell (root, read-only mounts, /proc)."""
    folder = Path(folder)
    if folder.is_symlink():
        raise OutputError(f"will not write into the {what} {folder}: it is a symbolic link")
    if folder.exists() and not folder.is_dir():
        raise OutputError(f"cannot use {folder} as the {what}: it is a file")
    if folder.is_dir() and not force:
        try:
            occupied = next(os.scandir(folder), None) is not None
        except OSError as exc:
            raise OutputError(f"cannot read the {what} {folder}: {_reason(exc)}") from None
        if occupied:
            raise OutputError(f"the {what} {folder} already holds files: use {flag} to "
                              "overwrite them, or choose another folder")
    ancestor = folder.absolute()
    while not ancestor.exists():
        ancestor = ancestor.parent
    try:
        if not ancestor.is_dir():
            raise NotADirectoryError(20, "Not a directory")
        os.rmdir(tempfile.mkdtemp(dir=ancestor, prefix=".rover-hil-check-"))
    except OSError as exc:
        raise OutputError(f"cannot write the {what} {folder}: {_reason(exc)}") from None
    return folder


def prepare_folder(folder: Path | str, what: str = "output folder", *, force: bool = False,
                   flag: str = "--force") -> Path:
    """Create the run folder ``folder`` (and its parents); an existing one must be empty
    unless ``force``. Refuses a symbolic link and a file in its place."""
    folder = check_folder(folder, what, force=force, flag=flag)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot create the {what} {folder}: {_reason(exc)}") from None
    return folder


__all__ = ["OutputError", "atomic_path", "check_folder", "check_stream_target", "check_target",
           "open_stream",
           "prepare_folder", "write_atomically"]
