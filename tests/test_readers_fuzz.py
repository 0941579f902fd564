"""Every data-file reader under hypothesis: arbitrary bytes and hostile structures.

The scenario, parameter, CSV and model.json readers either return an object that works
(a terrain of bounded size, a wheel model whose forces are finite, a data set the checks
accept) or raise their own user error (a ``ValueError`` with one line), never anything
else. Sizes are bounded so that no example can hang or take gigabytes.
"""

from __future__ import annotations

import json
import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rover_hil.discrepancy.dataset import load_dataset, parse_column_mapping
from rover_hil.discrepancy.errors import DataError
from rover_hil.discrepancy.plausibility import check_against_model
from rover_hil.plant.terrain import MAX_POINTS, TerrainError, terrain_from_spec
from rover_hil.scenarios import ScenarioError, scenario_from_toml
from rover_hil.wheel.errors import ModelFileError, ParameterError
from rover_hil.wheel.model import WheelModel, load_model, model_from_dict
from rover_hil.wheel.options import LITERAL, ModelOptions
from rover_hil.wheel.parameters import load_parameter_set

FUZZ = settings(max_examples=40, deadline=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])

HOSTILE_FLOATS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, 1e-320, 1e-9, 0.5, 1.0, 4.3, 30.0, 1e6, 1e300, -1.0]),
)
LEAVES = st.one_of(st.none(), st.booleans(), st.integers(min_value=-10**450, max_value=10**450),
                   HOSTILE_FLOATS, st.text(max_size=8))
JSONISH = st.recursive(LEAVES, lambda inner: st.lists(inner, max_size=4)
                       | st.dictionaries(st.text(max_size=6), inner, max_size=4), max_leaves=12)

SLIPS = np.array([-1.0, -0.3, 0.0, 0.3, 0.9, 1.0])


def one_line(error: Exception) -> None:
    text = str(error)
    assert text and "\n" not in text and len(text) < 600, text


def assert_model_works(model: WheelModel) -> None:
    """Finite forces and sinkage at slips across [-1, 1] and loads up to its capacity."""
    capacity = model.bearing_capacity_N()
    assert math.isfinite(capacity) and capacity > 0
    for load in (1e-3, 0.5 * capacity):
        result = model.evaluate(SLIPS, load)
        for name in ("drawbar_pull_N", "torque_Nm", "vertical_force_N", "sinkage_m"):
            assert np.all(np.isfinite(getattr(result, name))), (name, model)


# -- TOML written from a structure, so that tomllib's own types reach the readers --------

def toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    return json.dumps(str(value))


def toml_text(top: dict, tables: dict) -> str:
    lines = [f"{key} = {toml_value(value)}" for key, value in top.items()]
    for name, table in tables.items():
        lines.append(f"[{name}]")
        lines += [f"{key} = {toml_value(value)}" for key, value in table.items()]
    return "\n".join(lines) + "\n"


TOML_SCALARS = st.one_of(st.booleans(), st.integers(min_value=-10**30, max_value=10**30),
                         HOSTILE_FLOATS, st.text(alphabet="abcxyz01 ", max_size=6))
TOML_VALUES = st.one_of(TOML_SCALARS, st.lists(TOML_SCALARS, max_size=5),
                        st.lists(st.floats(-10, 10), min_size=2, max_size=5))

SOIL_KEYS = st.sampled_from(["cohesion", "friction_angle_deg", "friction_angle_rad",
                             "shear_deformation_m", "kc_N_m_n1", "kphi_N_m_n2", "n", "c1",
                             "c2_m", "c3", "sand"])
WHEEL_KEYS = st.sampled_from(["radius_m", "width_m", "shear_radius_m", "rim"])


@FUZZ
@given(top=st.dictionaries(st.sampled_from(["base", "name", "description", "extra"]),
                           TOML_VALUES, max_size=2),
       soil=st.dictionaries(SOIL_KEYS, TOML_VALUES, max_size=5),
       wheel=st.dictionaries(WHEEL_KEYS, TOML_VALUES, max_size=3),
       options=st.sampled_from([ModelOptions(), LITERAL, ModelOptions(vertical_balance=True)]))
def test_parameter_files_give_a_working_model_or_a_parameter_error(tmp_path_factory, top, soil,
                                                                     wheel, options):
    path = tmp_path_factory.mktemp("params") / "p.toml"
    path.write_text(toml_text(top, {"soil": soil, "wheel": wheel}))
    try:
        parameters = load_parameter_set(str(path))
    except ParameterError as exc:
        one_line(exc)
        return
    assert_model_works(WheelModel(parameters, options))


@FUZZ
@given(st.binary(max_size=400))
def test_parameter_files_of_arbitrary_bytes(tmp_path_factory, content):
    path = tmp_path_factory.mktemp("params") / "p.toml"
    path.write_bytes(content)
    try:
        assert_model_works(WheelModel(load_parameter_set(str(path))))
    except ParameterError as exc:
        one_line(exc)


# -- model.json ------------------------------------------------------------------------

def leaf_paths(data, prefix=()):
    if isinstance(data, dict):
        for key, value in data.items():
            yield prefix + (key,)
            yield from leaf_paths(value, prefix + (key,))
    elif isinstance(data, list):
        for i, value in enumerate(data):
            yield prefix + (i,)
            yield from leaf_paths(value, prefix + (i,))


@FUZZ
@given(st.data())
def test_model_files_with_any_value_spoilt_give_a_working_model_or_a_model_file_error(data):
    document = WheelModel().with_effect("grouser", 0.01).with_effect("dp_sensor_offset",
                                                                     0.5).to_dict()
    for _ in range(data.draw(st.integers(1, 3))):
        paths = list(leaf_paths(document))
        path = data.draw(st.sampled_from(paths))
        parent = document
        for key in path[:-1]:
            parent = parent[key]
        action = data.draw(st.sampled_from(["replace", "delete", "add"]))
        if action == "delete" and isinstance(parent, dict):
            del parent[path[-1]]
        elif action == "add" and isinstance(parent, dict):
            parent[data.draw(st.text(max_size=6))] = data.draw(JSONISH)
        else:
            parent[path[-1]] = data.draw(JSONISH)
    try:
        model = model_from_dict(json.loads(json.dumps(document)), where="model.json")
    except ModelFileError as exc:
        one_line(exc)
        return
    assert_model_works(model)


@FUZZ
@given(st.one_of(st.binary(max_size=400),
                 st.builds(lambda n, c: c * n, st.integers(1, 200_000), st.sampled_from(
                     [b"[", b"{\"a\":", b"1"]))))
def test_model_files_of_arbitrary_bytes(tmp_path_factory, content):
    path = tmp_path_factory.mktemp("model") / "m.json"
    path.write_bytes(content)
    try:
        assert_model_works(load_model(path))
    except ModelFileError as exc:
        one_line(exc)


# -- scenarios and terrain specs --------------------------------------------------------

TERRAIN_KEYS = st.sampled_from(["kind", "angle_deg", "start_x_m", "length_m", "height_m",
                                "center_x_m", "side", "extent_m", "x_m", "z_m", "left_z_m",
                                "right_z_m", "bumpiness"])
KINDS = st.one_of(st.sampled_from(["flat", "slope", "hump", "piecewise", "ramp"]), TOML_VALUES)


@FUZZ
@given(top=st.one_of(st.just({}), st.dictionaries(
           st.sampled_from(["name", "description", "duration_s", "seed", "extra"]),
           TOML_VALUES, max_size=2)),
       kind=KINDS,
       terrain=st.dictionaries(TERRAIN_KEYS, st.one_of(TOML_VALUES, st.sampled_from(
           ["left", "right"])), max_size=4),
       slip=st.one_of(st.just({}), st.dictionaries(
           st.sampled_from(["target_slip", "gain", "rover_mass_kg", "x"]), TOML_VALUES,
           max_size=2)))
def test_scenarios_give_a_bounded_terrain_or_a_scenario_error(top, kind, terrain, slip):
    text = toml_text(top, {"terrain": {"kind": kind, **terrain}, "slip": slip})
    try:
        scenario = scenario_from_toml(text, "fuzz.toml")
    except ScenarioError as exc:
        one_line(exc)
        return
    built = terrain_from_spec(scenario.terrain)
    for array in built.arrays():
        assert array.size <= MAX_POINTS + 300_000 and np.all(np.isfinite(array))
    assert 0 < scenario.duration_s <= 3600


@FUZZ
@given(st.text(max_size=300))
def test_scenarios_of_arbitrary_text(text):
    try:
        scenario_from_toml(text, "fuzz.toml")
    except ScenarioError as exc:
        one_line(exc)


@FUZZ
@given(st.one_of(JSONISH, st.dictionaries(TERRAIN_KEYS, JSONISH, max_size=4)))
def test_terrain_specs_of_any_structure(spec):
    try:
        built = terrain_from_spec(spec)
    except TerrainError as exc:
        one_line(exc)
        return
    assert all(np.all(np.isfinite(a)) for a in built.arrays())


# -- the measurement CSV ----------------------------------------------------------------

CELLS = st.one_of(
    st.sampled_from(["0.1", "0.5", "-0.2", "0.9", "1", "24.5", "30", "2.5", "0.012", "",
                     "nan", "inf", "-inf", "1e308", "1e-320", "-5", "abc", "smooth", "1e400"]),
    st.floats(-1e3, 1e3).map(lambda v: f"{v:.6g}"),
)
HEADER = st.lists(st.sampled_from(["slip", "load_N", "drawbar_pull_N", "torque_Nm",
                                   "sinkage_m", "experiment", "wheel", "s", "Fz"]),
                  min_size=1, max_size=6)
MAPPINGS = st.sampled_from(["", "slip=s", "load_N=Fz", "slip=s,load_N=Fz*0.001",
                            "sinkage_m=sinkage_m/1000", "drawbar_pull_N=wheel"])
FILTERS = st.lists(st.sampled_from(["wheel=smooth", "slip>0", "load_N<=30", "s!=0.1"]),
                   max_size=2)


@FUZZ
@given(header=HEADER, rows=st.lists(st.lists(CELLS, min_size=1, max_size=6), max_size=14),
       mapping=MAPPINGS, where=FILTERS)
def test_csv_files_give_a_checked_data_set_or_a_data_error(tmp_path_factory, header, rows,
                                                           mapping, where):
    path = tmp_path_factory.mktemp("csv") / "d.csv"
    path.write_text("\n".join(",".join(r) for r in [header, *rows]) + "\n")
    try:
        data = load_dataset(path, parse_column_mapping(mapping), where)
        assert np.all(np.isfinite(data.slip)) and np.all(np.abs(data.slip) <= 1.0)
        assert np.all(np.isfinite(data.load_N)) and np.all(data.load_N > 0)
        assert data.n_values() > 0
        warnings = check_against_model(data, WheelModel())
        assert all(isinstance(w, str) and "\n" not in w for w in warnings)
    except DataError as exc:
        one_line(exc)


@FUZZ
@given(st.binary(max_size=400))
def test_csv_files_of_arbitrary_bytes(tmp_path_factory, content):
    path = tmp_path_factory.mktemp("csv") / "d.csv"
    path.write_bytes(content)
    try:
        load_dataset(path)
    except DataError as exc:
        one_line(exc)
