"""Checks on values read from files and command lines: type, finiteness, range.

Every reader (``model.json``, ``--params`` TOML, scenario TOML, the plant's terrain spec,
the measurement CSV) checks what it read with these before it builds anything, and raises
its own user-error type (``ModelFileError``, ``ParameterError``, ``ScenarioError``,
``TerrainError``, ``DataError``: all ``ValueError``), passed in as ``error``, with one
sentence naming the value and what is wrong with it. The command line turns those into
one line and a non-zero exit, never a traceback.

A number here is a real number (``int``, ``float``, a numpy scalar) that is finite as a
``float``; ``bool`` is not a number (``true`` in a file is not 1), and an integer too
large for a float is refused rather than overflowing later.
"""

from __future__ import annotations

import math
import sys
from numbers import Integral, Real
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

_SHOWN_CHARS = 40


def shown(value) -> str:
    """``repr(value)``, cut short: an error message stays one readable line."""
    if value is None:
        return "null"
    text = repr(value)
    return text if len(text) <= _SHOWN_CHARS else text[:_SHOWN_CHARS - 3] + "..."


def number(value, name: str, error: type[Exception], *, low: float | None = None,
           high: float | None = None, low_open: bool = False, high_open: bool = False,
           unit: str = "") -> float:
    """``value`` as a finite float within [low, high] (ends open if ``*_open``)."""
    if isinstance(value, bool) or not isinstance(value, Real):
        raise error(f"{name} must be a number, got {shown(value)}")
    try:
        result = float(value)
    except OverflowError:
        digits = int(int(value).bit_length() * math.log10(2)) + 1
        raise error(f"{name} is too large a number (about {digits} digits)") from None
    if not math.isfinite(result):
        raise error(f"{name} must be a finite number, got {shown(value)}")
    too_low = low is not None and (result <= low if low_open else result < low)
    too_high = high is not None and (result >= high if high_open else result > high)
    if too_low or too_high:
        raise error(f"{name} = {result:g}{' ' + unit if unit else ''} is outside "
                    f"{interval(low, high, low_open, high_open, unit)}")
    return result


def positive(value, name: str, error: type[Exception], *, high: float | None = None,
             unit: str = "") -> float:
    return number(value, name, error, low=0.0, low_open=True, high=high, unit=unit)


def integer(value, name: str, error: type[Exception], *, low: int | None = None,
            high: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, Integral):
        raise error(f"{name} must be an integer, got {shown(value)}")
    if (low is not None and value < low) or (high is not None and value > high):
        raise error(f"{name} = {shown(value)} is outside {interval(low, high)}")
    return value


def text(value, name: str, error: type[Exception], *, choices=None, max_chars: int = 1000) -> str:
    if not isinstance(value, str):
        raise error(f"{name} must be text, got {shown(value)}")
    if choices is not None and value not in choices:
        raise error(f"{name} = {shown(value)}: choose one of {', '.join(map(str, choices))}")
    if len(value) > max_chars:
        raise error(f"{name} is {len(value)} characters long (at most {max_chars})")
    return value


def flag(value, name: str, error: type[Exception]) -> bool:
    if not isinstance(value, bool):
        raise error(f"{name} must be true or false, got {shown(value)}")
    return value


def table(value, name: str, error: type[Exception]) -> dict:
    """A dict with text keys (a TOML table, a JSON object)."""
    if not isinstance(value, dict):
        raise error(f"{name} must be a table of names and values, got {shown(value)}")
    for key in value:
        if not isinstance(key, str):
            raise error(f"{name} has a key {shown(key)} that is not a name")
    return value


def numbers(value, name: str, error: type[Exception], *, max_items: int = 100_000,
            low: float | None = None, high: float | None = None,
            unit: str = "") -> list[float]:
    """A list of finite numbers, at most ``max_items`` of them."""
    if not isinstance(value, (list, tuple)):
        raise error(f"{name} must be a list of numbers, got {shown(value)}")
    if len(value) > max_items:
        raise error(f"{name} has {len(value)} values (at most {max_items})")
    return [number(v, f"{name}[{i}]", error, low=low, high=high, unit=unit)
            for i, v in enumerate(value)]


def interval(low, high, low_open: bool = False, high_open: bool = False, unit: str = "") -> str:
    lo = "−∞" if low is None else f"{low:g}"
    hi = "∞" if high is None else f"{high:g}"
    left = "(" if low_open or low is None else "["
    right = ")" if high_open or high is None else "]"
    return f"{left}{lo}, {hi}{right}{' ' + unit if unit else ''}"


MAX_FILE_BYTES = 10_000_000  # a parameter, model or scenario file is a few kB


def read_toml(path, error: type[Exception], what: str) -> dict:
    """The TOML file ``path`` as a dict; ``error`` with one sentence if it cannot be read."""
    text = read_text(path, error, what)
    try:
        return tomllib.loads(text)
    except (tomllib.TOMLDecodeError, RecursionError) as exc:
        raise error(f"{path}: not a valid TOML {what} ({exc})") from None


def read_text(path, error: type[Exception], what: str) -> str:
    """The UTF-8 text of ``path`` (at most `MAX_FILE_BYTES`); ``error`` if it cannot be."""
    path = Path(path)
    try:
        with path.open("rb") as handle:
            data = handle.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise error(f"{path}: cannot read the {what} ({exc.strerror})") from None
    if len(data) > MAX_FILE_BYTES:
        raise error(f"{path}: the {what} is larger than {MAX_FILE_BYTES // 1_000_000} MB")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{path}: the {what} is not UTF-8 text (byte 0x{data[exc.start]:02x} "
                    f"at offset {exc.start})") from None


__all__ = ["MAX_FILE_BYTES", "flag", "integer", "interval", "number", "numbers", "positive",
           "read_text", "read_toml", "shown", "table", "text"]
