"""The command line shared by the generated files (SPEC.md, vectors.json, rover.dbc): write
them, print them, or check that the committed copy is current."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any


def _print(text: str, encoding: str) -> None:
    """Print ``text`` as ``encoding`` bytes, so that ``> file`` gives the committed bytes."""
    buffer = getattr(sys.stdout, "buffer", None)
    if encoding.lower().replace("_", "-") in ("utf-8", "utf8") or buffer is None:
        sys.stdout.write(text)
        return
    sys.stdout.flush()
    buffer.write(text.encode(encoding))
    buffer.flush()


def generated_file_main(prog: str, description: str | None, path: Path, render: Callable[..., str],
                        argv: list[str] | None = None, *, encoding: str = "utf-8",
                        newline: str | None = None,
                        add_arguments: Callable[[argparse.ArgumentParser], None] | None = None,
                        is_committed: Callable[[argparse.Namespace], bool] | None = None,
                        ) -> int:
    """Write ``path``, print it (``--stdout``), write it elsewhere (``--out FILE``) or check it.

    Generators with options of their own pass ``add_arguments`` (called with the parser);
    ``render`` then takes the parsed arguments. ``is_committed(args)`` says whether those
    options render the committed file: if not, the text goes to ``--out FILE`` or stdout,
    never to ``path``, and ``--check`` is refused. ``--check`` ignores line-ending style
    (``\\r\\n`` or ``\\n``), so that a checkout converting line endings is not stale.
    """
    parser = argparse.ArgumentParser(prog=prog, description=description)
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--check", action="store_true", help=f"exit 1 if {path.name} is stale")
    group.add_argument("--stdout", action="store_true", help="print instead of writing")
    group.add_argument("--out", type=Path, metavar="FILE", help=f"write FILE instead of {path.name}")
    if add_arguments is not None:
        add_arguments(parser)
    args = parser.parse_args(argv)
    committed = is_committed is None or is_committed(args)
    if args.check and not committed:
        parser.error(f"--check compares {path.name}, which is rendered with the default options")
    render_args: tuple[Any, ...] = () if add_arguments is None else (args,)
    text = render(*render_args)
    if args.stdout or (not committed and args.out is None):
        _print(text, encoding)
        return 0
    if args.check:
        current = (path.read_text(encoding=encoding, errors="replace")
                   if path.exists() else "")
        if current != text.replace("\r\n", "\n"):
            print(f"{path} is out of date: run {prog}", file=sys.stderr)
            return 1
        print(f"{path} is up to date")
        return 0
    target = args.out or path
    with open(target, "w", encoding=encoding, newline=newline) as file:
        file.write(text)
    print(f"wrote {target}")
    return 0
