"""The self-test: effects hidden in synthetic data on several designs, the workflow sees
only the data (run with ``-s`` to see the confusion matrices).

Properties, on seed 1000, which the benchmark's matrix (seeds from 0) and the documented
numbers never used:

- nothing is named on clean data, in any design (one clean run per design here; the
  benchmark runs three);
- on ``irregular-loads`` and ``small-24``, where every library effect is detectable at
  its strength (λ well above the line), at least 80 % of the detectable runs name exactly
  the hidden effect (the benchmark measures 100 % on seeds 0–1 on every design but the
  ones whose λ says the data cannot show the effect);
- on the small designs (12 and 24 points) no run names a wrong effect: where the data do
  not tell, the answer is none, ambiguous, unexplained or "too few points"; also with the
  strengths at 0.3× on 12 points, where most effects are below the detectable line (on
  seed 0, which docs/selftest.md shows, the workflow does name a grouser for a torque
  offset at λ = 6 there: this property is not yet one the workflow guarantees on every
  seed).

The full matrix (every design, more seeds) is ``python benchmarks/discrepancy.py
--selftest``.
"""

from __future__ import annotations

import pytest

from rover_hil.discrepancy.confusion import (
    FALSE_NAME,
    MISS,
    RIGHT,
    classify,
    confusion,
    format_confusion,
    outcome_label,
)
from rover_hil.discrepancy.designs import DESIGNS
from rover_hil.discrepancy.selftest import plan, run_cases, run_selftest

FIRST_SEED = 1000
RATE_DESIGNS = ("irregular-loads", "small-24")
SMALL_DESIGNS = ("small-12", "small-24")
MIN_RIGHT_RATE = 0.8
WEAK = 0.3


@pytest.fixture(scope="module")
def report():
    cases = plan(list(DESIGNS), seeds=0, clean_seeds=1, first_seed=FIRST_SEED)
    cases += [c for c in plan(sorted({*RATE_DESIGNS, *SMALL_DESIGNS}), seeds=1, clean_seeds=0,
                              first_seed=FIRST_SEED) if c.hidden]
    cases += plan(["small-12"], seeds=1, clean_seeds=0, first_seed=FIRST_SEED,
                  strength_scale=WEAK)
    calls = []
    out = run_cases(cases, progress=lambda done, total, text: calls.append((done, total)))
    out["progress_calls"] = calls
    print()
    print(format_confusion(out))
    return out


@pytest.mark.slow
def test_nothing_is_named_on_clean_data_in_any_design(report):
    clean = [c for c in report["cases"] if not c["hidden"]]
    assert {c["design"] for c in clean} == set(DESIGNS)
    named = [(c["design"], c["seed"], c["named"]) for c in clean if c["named"]]
    assert named == []


@pytest.mark.slow
def test_detectable_effects_are_named_where_the_evidence_allows(report):
    for design in RATE_DESIGNS:
        runs = [c for c in report["cases"] if c["design"] == design and len(c["hidden"]) == 1]
        detectable = [c for c in runs if c["detectable"]]
        assert len(detectable) >= 6, (design, [(c["truth"], c["detectability_chi2"]) for c in runs])
        right = [c for c in detectable if c["class"] == RIGHT]
        assert len(right) >= MIN_RIGHT_RATE * len(detectable), (
            design, [(c["truth"], c["outcome"]) for c in detectable])


@pytest.mark.slow
def test_small_designs_answer_without_naming_a_wrong_effect(report):
    runs = [c for c in report["cases"] if c["design"] in SMALL_DESIGNS and c["hidden"]]
    assert len(runs) == 7 * len(SMALL_DESIGNS) + 7
    weak = [c for c in runs if not c["detectable"]]
    assert len(weak) >= 5  # most of the weak ones are below the line: the case in point
    wrong = [(c["design"], c["truth"], c["outcome"]) for c in runs if c["class"] == FALSE_NAME]
    assert wrong == []


@pytest.mark.slow
def test_progress_counts_every_piece_of_work_up_to_the_total(report):
    calls = report["progress_calls"]
    total = report["work_items"]
    assert [done for done, _ in calls] == list(range(1, total + 1))
    assert {t for _, t in calls} == {total}
    assert total > report["runs"]  # the λ fits and the transfer's first runs count too


def test_a_verdict_the_self_test_does_not_know_gets_its_own_column():
    too_few = "too few points to tell grouser from exit_angle"
    runs = [
        {"design": "d", "hidden": {}, "truth": "none", "named": [], "verdict": "none"},
        {"design": "d", "hidden": {}, "truth": "none", "named": ["grouser"], "verdict": "named"},
        {"design": "d", "hidden": {"grouser": 0.01}, "truth": "grouser", "named": [],
         "verdict": too_few, "detectable": True},
        {"design": "d", "hidden": {"grouser": 0.01}, "truth": "grouser",
         "named": ["exit_angle"], "verdict": "named", "detectable": True},
        {"design": "d", "hidden": {"grouser": 0.01}, "truth": "grouser", "named": ["grouser"],
         "verdict": "named", "detectable": True},
    ]
    for r in runs:
        r["outcome"] = outcome_label(r["named"], r["verdict"])
        r["class"] = classify(r["hidden"], r["named"], r["verdict"])
    assert [r["class"] for r in runs] == [RIGHT, FALSE_NAME, MISS, FALSE_NAME, RIGHT]
    block = confusion(runs)["d"]
    assert block["matrix"]["grouser"] == {too_few: 1, "exit_angle": 1, "grouser": 1}
    assert block["columns"][-1] == too_few
    s = block["summary"]
    assert (s["clean_false_names"], s["wrong_names"], s["misses"], s["right_detectable"]) == \
        (1, 1, 1, 1)
    assert too_few in format_confusion({"confusion": confusion(runs)})


def test_unknown_designs_and_settings_are_refused_by_name():
    with pytest.raises(ValueError, match="unknown self-test design.*nope"):
        run_selftest(designs=["nope"])
    with pytest.raises(ValueError, match="unknown setting.*accept_bic"):
        run_selftest(designs=["small-12"], overrides={"accept_bic": 3.0})
