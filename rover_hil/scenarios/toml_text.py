"""TOML text for the few shapes a run's scenario file holds: numbers (exact: ``repr``),
texts, booleans, lists of numbers, one level of tables and arrays of tables."""

from __future__ import annotations

import json
import math


def _value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"TOML has no {value!r} here")
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)  # a JSON string is a TOML basic string
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_value(v) for v in value) + "]"
    raise TypeError(f"no TOML for {type(value).__name__}")


def toml_text(data: dict) -> str:
    """``data`` as TOML: plain keys first, then ``[table]`` for a dict and ``[[name]]`` per
    entry for a list of dicts."""
    lines, tables = [], []
    for key, value in data.items():
        if isinstance(value, dict):
            tables.append(f"\n[{key}]")
            tables += [f"{k} = {_value(v)}" for k, v in value.items()]
        elif isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
            for entry in value:
                tables.append(f"\n[[{key}]]")
                tables += [f"{k} = {_value(v)}" for k, v in entry.items()]
        elif isinstance(value, list) and not value:
            continue  # an empty array of tables: nothing to say
        else:
            lines.append(f"{key} = {_value(value)}")
    return "\n".join(lines + tables) + "\n"


__all__ = ["toml_text"]
