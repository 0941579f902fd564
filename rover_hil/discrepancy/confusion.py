"""The self-test's bookkeeping: what a run named, whether that was right, and the confusion
matrix per design.

A run's *outcome* is the effects it named (sorted, joined by ``+``) or, when it named
none, its verdict string as the workflow returned it (``none``, ``ambiguous``,
``unexplained``, or whatever else the workflow answers, such as "too few points": each
unknown verdict gets a column of its own). Each run is then one of:

- ``right``: it named exactly what was hidden, or answered ``none`` on clean data;
- ``false name``: it named something that was not hidden (anything on clean data, or the
  wrong effect), the error that matters most;
- ``miss``: it named nothing wrong but not everything hidden (``none``, ``ambiguous``,
  ``unexplained``, a "too few points" answer, or one of two hidden effects); on clean
  data, any answer but ``none`` that names nothing.

Right names are only *required* where the data can show the effect: where its
detectability λ (:mod:`.selftest`) reaches :data:`DETECTABLE_CHI2`.
"""

from __future__ import annotations

from collections import Counter

from rover_hil.wheel.effects import LIBRARY

RIGHT, FALSE_NAME, MISS = "right", "false name", "miss"
# λ of a 1-parameter test whose threshold is ΔBIC ≥ 10 (Δχ² ≥ 10 + ln N ≈ 14) is met at
# least 9 times in 10 from λ ≈ 40; 60 leaves room for the noise estimate's own error.
# This is the self-test's line between "the data show it" and "they may not", not a
# threshold of the workflow.
DETECTABLE_CHI2 = 60.0
_SHORT = {"grouser": "grou", "slip_sinkage": "slsk", "bulldozing": "bull",
          "exit_angle": "exit", "dp_sensor_offset": "dpo", "sinkage_sensor_offset": "sko",
          "torque_sensor_offset": "tqo", "none": "none", "unexplained": "unexp",
          "ambiguous": "ambig"}
_VERDICT_ORDER = ("none", "ambiguous", "unexplained")


def outcome_label(named: list[str], verdict: str) -> str:
    return "+".join(sorted(named)) if named else str(verdict)


def classify(hidden: dict[str, float], named: list[str], verdict: str) -> str:
    if set(named) - set(hidden):
        return FALSE_NAME
    if named and set(named) == set(hidden):
        return RIGHT
    if not hidden and verdict == "none":
        return RIGHT
    return MISS


def _column_key(label: str) -> tuple:
    parts = label.split("+")
    if all(p in LIBRARY for p in parts):
        return (0, len(parts), [list(LIBRARY).index(p) for p in parts])
    if label in _VERDICT_ORDER:
        return (1, _VERDICT_ORDER.index(label), [])
    return (2, 0, [label])


def design_summary(results: list[dict]) -> dict:
    """Counts over one design's runs: clean runs and false names on them; runs with
    effects hidden, split right / false name / miss; right names over the detectable
    single-effect runs."""
    clean = [r for r in results if not r["hidden"]]
    hidden = [r for r in results if r["hidden"]]
    detectable = [r for r in hidden if r.get("detectable")]
    counts = Counter(r["class"] for r in hidden)
    right_detectable = sum(r["class"] == RIGHT for r in detectable)
    return {
        "clean_runs": len(clean),
        "clean_false_names": sum(r["class"] == FALSE_NAME for r in clean),
        "clean_none": sum(r["class"] == RIGHT for r in clean),
        "effect_runs": len(hidden),
        "right": counts[RIGHT],
        "wrong_names": counts[FALSE_NAME],
        "misses": counts[MISS],
        "detectable_runs": len(detectable),
        "right_detectable": right_detectable,
        "right_rate_detectable": right_detectable / len(detectable) if detectable else None,
        "false_names": sum(r["class"] == FALSE_NAME for r in results),
    }


def confusion(results: list[dict]) -> dict:
    """Per design: the matrix (truth row → outcome column → count), its columns in
    order, the λ of each row, and :func:`design_summary`."""
    out = {}
    for design in dict.fromkeys(r["design"] for r in results):
        runs = [r for r in results if r["design"] == design]
        matrix: dict[str, Counter] = {}
        lam = {}
        for r in runs:
            matrix.setdefault(r["truth"], Counter())[r["outcome"]] += 1
            lam[r["truth"]] = r.get("detectability_chi2")
        columns = sorted({o for c in matrix.values() for o in c}, key=_column_key)
        out[design] = {"matrix": {row: dict(c) for row, c in matrix.items()},
                       "columns": columns, "detectability": lam,
                       "summary": design_summary(runs)}
    return out


def _short(label: str) -> str:
    return "+".join(_SHORT.get(part, part) for part in label.split("+"))


def format_design(name: str, block: dict, description: str = "") -> str:
    s = block["summary"]
    rate = s["right_rate_detectable"]
    head = [f"{name}" + (f": {description}" if description else ""),
            f"  false names {s['false_names']} (on clean data {s['clean_false_names']} of "
            f"{s['clean_runs']}, wrong effect {s['wrong_names']} of {s['effect_runs']}); "
            f"clean data answered none {s['clean_none']} of {s['clean_runs']}; "
            + (f"misses {s['misses']}; right {s['right']} of {s['effect_runs']}"
               if s["effect_runs"] else "no effect hidden")
            + (f", {s['right_detectable']} of {s['detectable_runs']} detectable "
               f"({100 * rate:.0f} %)" if rate is not None else "")]
    columns = block["columns"]
    width = max(5, *(len(_short(c)) for c in columns))
    rows = list(block["matrix"])
    row_width = max(len(r) for r in rows) + 2
    lines = ["  " + " " * row_width + " ".join(f"{_short(c):>{width}}" for c in columns)]
    for row in rows:
        lam = block["detectability"].get(row)
        tag = "" if lam is None else f"  λ = {lam:.0f}" + (
            "" if lam >= DETECTABLE_CHI2 else " (below detectable)")
        lines.append("  " + f"{row:<{row_width}}" + " ".join(
            f"{block['matrix'][row].get(c, 0) or '.':>{width}}" for c in columns) + tag)
    return "\n".join(head + lines)


def format_confusion(report: dict) -> str:
    """Every design's matrix (truth rows × outcome columns) with its counts, and a legend
    of the short column names."""
    blocks = report["confusion"]
    descriptions = report.get("descriptions", {})
    parts = [format_design(n, b, descriptions.get(n, "")) for n, b in blocks.items()]
    used = sorted({p for b in blocks.values() for c in b["columns"] for p in c.split("+")})
    parts.append("columns: " + ", ".join(f"{_SHORT.get(u, u)} = {u}" for u in used
                                         if _SHORT.get(u, u) != u))
    return "\n\n".join(parts)
