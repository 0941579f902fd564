"""Hostile and implausible files given to each reader, as a user would give them.

Each case is one that crashed with a traceback, allocated gigabytes or printed NaN forces
with exit code 0 before the readers checked what they read: now it is one sentence naming
the problem and a non-zero exit, through the command a user types.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tracemalloc

import pytest
from click.testing import CliRunner

from rover_hil.cli import main
from rover_hil.plant.__main__ import terrain_spec_argument as plant_terrain_spec
from rover_hil.plant.terrain import TerrainError, terrain_from_spec
from rover_hil.scenarios import ScenarioError, load_scenario
from rover_hil.wheel.model import WheelModel


def refused(args, *needles):
    """Run ``rover-hil ARGS`` in this process: it must fail in one sentence naming the
    problem, with no traceback."""
    result = CliRunner().invoke(main, [str(a) for a in args])
    assert result.exit_code not in (0, None), result.output
    assert not isinstance(result.exception, Exception) or isinstance(result.exception,
                                                                       SystemExit), \
        f"uncaught {result.exception!r}"
    assert "Traceback" not in result.output
    error_lines = [line for line in result.output.splitlines() if line.startswith("Error")]
    assert len(error_lines) == 1, result.output
    for needle in needles:
        assert needle in error_lines[0], result.output
    return error_lines[0]


def model_file(tmp_path, change) -> str:
    data = WheelModel().to_dict()
    change(data)
    path = tmp_path / "model.json"
    path.write_text(json.dumps(data))
    return str(path)


def set_in(*keys_and_value):
    *keys, value = keys_and_value

    def change(data):
        for key in keys[:-1]:
            data = data[key]
        data[keys[-1]] = value
    return change


# -- model.json ---------------------------------------------------------------------------

def test_deeply_nested_model_json_is_refused(tmp_path):
    (tmp_path / "m.json").write_text("[" * 100_000)
    refused(["wheel", "--model", tmp_path / "m.json"], "nests too deeply")


def test_model_json_with_a_byte_that_is_not_utf8_is_refused(tmp_path):
    (tmp_path / "m.json").write_bytes(b'{"format": "\xff"}')
    refused(["wheel", "--model", tmp_path / "m.json"], "not UTF-8", "0xff")


@pytest.mark.parametrize("change, needles", [
    (set_in("parameters", "wheel", "4"), ("[wheel] must be a table",)),
    (set_in("parameters", "soil", "n", 10**400), ("soil.n", "too large")),
    (set_in("parameters", "wheel", "width_m", None), ("wheel.width_m", "must be a number")),
    (set_in("parameters", "soil", "cohesion", float("nan")), ("soil.cohesion", "finite")),
    (lambda d: d["parameters"]["soil"].update(kc_N_m_n1=0.0, kphi_N_m_n2=0.0),
     ("Bekker modulus",)),
    (set_in("parameters", "soil", "kc_N_m_n1", 1e308), ("soil.kc_N_m_n1", "outside")),
    (set_in("options", "vertical_balance", None), ("options.vertical_balance",
                                                   "true or false")),
    (set_in("effects", [{"name": "grouser", "value": 5.0}]), ("grouser", "outside its range")),
], ids=["wheel-is-text", "400-digit-integer", "null-width", "nan-cohesion", "zero-modulus",
        "huge-modulus", "null-option", "effect-out-of-range"])
def test_model_json_values_are_checked_before_the_model_runs(tmp_path, change, needles):
    refused(["wheel", "--model", model_file(tmp_path, change)], *needles)


def test_emulate_refuses_a_model_its_plant_would_die_on(tmp_path):
    # The plant used to die during start-up with a TypeError from int(None).
    path = model_file(tmp_path, set_in("options", "vertical_balance", None))
    refused(["emulate", "--lockstep", "--model", path], "options.vertical_balance")


# -- --params TOML ------------------------------------------------------------------------

@pytest.mark.parametrize("text, needles", [
    ("base = []\n", ("base must be text",)),
    ('[soil]\nfriction_angle_deg = "30"\n', ("soil.friction_angle_deg", "must be a number")),
    ("[soil]\nfriction_angle_deg = nan\n", ("soil.friction_angle_deg", "finite")),
    ("[wheel]\nradius_m = 1e300\n", ("wheel.radius_m", "outside")),
    ("[soli]\nn = 1.0\n", ("unknown key(s) soli",)),
])
def test_parameter_files_are_checked(tmp_path, text, needles):
    (tmp_path / "p.toml").write_text(text)
    refused(["wheel", "--params", tmp_path / "p.toml"], *needles)


# -- scenario TOML and terrain specs -------------------------------------------------------

@pytest.mark.parametrize("text, needles", [
    ('[terrain]\nkind = [1]\n', ("unknown terrain kind [1]",)),
    ('[terrain]\nkind = "hump"\nlength_m = inf\n', ("length_m", "finite")),
    ('[terrain]\nkind = "hump"\nlength_m = nan\n', ("length_m", "finite")),
    ('[terrain]\nkind = "flat"\nlength_m = nan\n', ("length_m", "finite")),
    ('[terrain]\nkind = "slope"\nangle_deg = 4.0\nstart_x_m = nan\n', ("start_x_m", "finite")),
    ('[terrain]\nkind = "hump"\nlength_m = 1e6\n', ("length_m", "outside (0, 1000] m")),
    ('duration_s = true\n', ("duration_s", "must be a number")),
    ('[slip]\ngain = nan\n', ("slip.gain", "finite")),
    ("a = " + "[" * 100_000 + "\n", ("not valid TOML",)),
], ids=["kind-list", "inf-length", "nan-hump-length", "nan-flat-length", "nan-start",
        "huge-hump", "bool-duration", "nan-gain", "deep-toml"])
def test_scenario_files_are_checked(tmp_path, text, needles):
    (tmp_path / "s.toml").write_text(text)
    with pytest.raises(ScenarioError) as caught:
        load_scenario(str(tmp_path / "s.toml"))
    message = str(caught.value)
    assert "\n" not in message and len(message) < 300
    for needle in needles:
        assert needle in message


@pytest.mark.parametrize("text, needle", [
    ('[terrain]\nkind = [1]\n', "unknown terrain kind [1]"),
    ('[terrain]\nkind = "hump"\nlength_m = inf\n', "finite"),
], ids=["kind-list", "inf-length"])
def test_emulate_refuses_a_scenario_that_crashed_it(tmp_path, text, needle):
    # Both were tracebacks (TypeError, OverflowError) before the boards started.
    (tmp_path / "s.toml").write_text(text)
    refused(["emulate", "--lockstep", "--scenario", tmp_path / "s.toml"], needle)


def test_a_huge_hump_is_refused_before_anything_is_allocated(tmp_path):
    # length_m = 1e6 used to build 2e8 samples (9.6 GB) before the plant refused them.
    (tmp_path / "s.toml").write_text('[terrain]\nkind = "hump"\nlength_m = 1e6\n')
    tracemalloc.start()
    try:
        with pytest.raises(ScenarioError, match="length_m"):
            load_scenario(str(tmp_path / "s.toml"))
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 20e6


@pytest.mark.parametrize("spec", [
    {"kind": "piecewise", "x_m": [0.0, float("nan")], "z_m": [0.0, 0.0]},
    {"kind": "piecewise", "x_m": [0.0, 1.0], "z_m": [0.0, "up"]},
    {"kind": "flat", "length_m": True},
    {"kind": "hump", "side": 1},
    {"kind": "hump", "height_m": "1"},
])
def test_terrain_specs_name_the_bad_value(spec):
    with pytest.raises(TerrainError, match="must be|finite"):
        terrain_from_spec(spec)


def test_the_plant_process_refuses_a_bad_terrain_spec():
    spec = '{"kind": "hump", "length_m": 1e6}'
    done = subprocess.run([sys.executable, "-m", "rover_hil.plant", "--terrain", spec],
                          stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert "length_m = 1e+06 m is outside" in done.stderr
    assert "Traceback" not in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("spec, message", [
    ('{"a": ' + "[" * 100_000, "nests too deeply"),
    ('{"kind": "slope", "angle_deg": 1' + "0" * 5000 + "}", "too long a number"),
], ids=["deep-json", "5000-digit-integer"])
def test_the_plants_terrain_argument_refuses_json_it_cannot_parse(spec, message):
    with pytest.raises(TerrainError, match=message) as caught:
        plant_terrain_spec(spec)
    assert len(str(caught.value)) < 300


# -- the wheel command ------------------------------------------------------------------

def test_wheel_refuses_an_effect_value_outside_its_range():
    refused(["wheel", "--effect", "grouser=5"], "grouser", "outside its range [0, 0.03] m")


def test_wheel_says_when_a_load_is_more_than_the_soil_carries():
    result = CliRunner().invoke(main, ["wheel", "--load", "24.5,1e6", "--slip", "0.3"])
    assert result.exit_code == 0
    assert "more than the soil carries" in result.stderr
    assert "at 1 of 2 points, load 1e+06 N" in result.stderr
    quiet = CliRunner().invoke(main, ["wheel", "--load", "24.5", "--slip", "0.3"])
    assert quiet.stderr == ""


# -- the measurement CSV ------------------------------------------------------------------

def test_a_load_of_1e308_is_refused_before_the_fit(tmp_path):
    rows = "\n".join(f"{s},1e308,{s * 10}" for s in (0.1, 0.2, 0.3, 0.4, 0.5, 0.6))
    (tmp_path / "d.csv").write_text("slip,load_N,drawbar_pull_N\n" + rows + "\n")
    refused(["discrepancy", tmp_path / "d.csv", "--out", tmp_path / "out", "--quiet"],
            "line 2, column 'load_N'", "load_N 1e+308 in SI units")
    assert not (tmp_path / "out").exists()
