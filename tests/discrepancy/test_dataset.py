"""Reading measurements: column mapping with units, row filters, and clear errors."""

from __future__ import annotations

import numpy as np
import pytest

from rover_hil.discrepancy.dataset import load_dataset, parse_column_mapping, parse_row_filter
from rover_hil.discrepancy.errors import DataError

CSV = """wheel,trial,s,Fz,Fx,h_mm
smooth,1,0.1,20.0,1.5,12.0
smooth,2,0.5,21.0,3.0,
grouser,1,0.1,19.5,2.5,13.5
grouser,1,0.9,22.0,4.0,20.0
"""


@pytest.fixture
def csv_file(tmp_path):
    path = tmp_path / "bed.csv"
    path.write_text(CSV)
    return path


MAPPING = "slip=s,load_N=Fz,drawbar_pull_N=Fx,sinkage_m=h_mm*0.001,experiment=trial"


def test_mapping_renames_and_converts_units(csv_file):
    data = load_dataset(csv_file, parse_column_mapping(MAPPING))
    assert data.n_points == 4
    np.testing.assert_allclose(data.slip, [0.1, 0.5, 0.1, 0.9])
    np.testing.assert_allclose(data.channels["sinkage_m"][[0, 2, 3]], [0.012, 0.0135, 0.020])
    assert np.isnan(data.channels["sinkage_m"][1])  # empty cell: not measured there
    assert list(data.experiment) == ["1", "2", "1", "1"]
    divided = load_dataset(csv_file, parse_column_mapping(
        "slip=s,load_N=Fz,drawbar_pull_N=Fx,sinkage_m=h_mm/1000"))
    np.testing.assert_allclose(divided.channels["sinkage_m"], data.channels["sinkage_m"])


@pytest.mark.parametrize("where, expected", [
    (["wheel=smooth"], 2),
    (["wheel!=smooth"], 2),
    (["wheel=grouser", "s>0.5"], 1),
    (["load_N>=20"], 3),  # a mapped field when the file has no such column
    (["trial=1.0"], 3),  # numbers compare as numbers
])
def test_filters(csv_file, where, expected):
    data = load_dataset(csv_file, parse_column_mapping(MAPPING), where)
    assert data.n_points == expected


def test_the_packaged_paper_data_reads_as_is(paper_csv):
    data = load_dataset(paper_csv, where=["source=experiment"])
    assert data.n_points == 18
    assert data.warnings == ()  # nothing implausible (docs/data-checks.md)
    assert data.measured_channels == ("drawbar_pull_N",)
    assert set(np.unique(data.load_N)) == {24.5, 34.3}


@pytest.mark.parametrize("content, mapping, where, message", [
    (CSV, "slip=s,load_N=Fz", [], "no measured channel"),
    (CSV, "slip=s,load_N=Fz,drawbar_pull_N=Fx_N", [], "no column 'Fx_N'"),
    (CSV, "load_N=Fz,drawbar_pull_N=Fx", [], "no 'slip' column"),
    (CSV.replace("0.5,21.0", "0.5,heavy"), MAPPING, [], "line 3, column 'Fz': 'heavy' is not"),
    (CSV, MAPPING, ["wheel=smoth"], "no rows of"),
    (CSV, MAPPING, ["colour=red"], "no column 'colour'"),
    (CSV.replace("0.9,22.0", "90,22.0"), MAPPING, [], "outside [-1, 1]"),
    (CSV.replace("0.9,22.0", "0.9,-2"), MAPPING, [], "must be positive"),
    ("", MAPPING, [], "empty"),
    ("s,Fz,Fx\n", "slip=s,load_N=Fz,drawbar_pull_N=Fx", [], "no data rows"),
    ("s,Fz,Fx\n0.1,20\n", "slip=s,load_N=Fz,drawbar_pull_N=Fx", [], "2 fields"),
])
def test_bad_input_is_one_clear_sentence(tmp_path, content, mapping, where, message):
    path = tmp_path / "bad.csv"
    path.write_text(content)
    with pytest.raises(DataError) as info:
        load_dataset(path, parse_column_mapping(mapping), where)
    assert message in str(info.value)


@pytest.mark.parametrize("text, message", [
    ("slip", "TARGET=COLUMN"),
    ("speed=v", "unknown target 'speed'"),
    ("sinkage_m=h*milli", "not a number"),
    ("sinkage_m=h/0", "division by zero"),
])
def test_bad_mappings(text, message):
    with pytest.raises(DataError, match=message):
        parse_column_mapping(text)


def test_bad_filter():
    with pytest.raises(DataError, match="COLUMN=VALUE"):
        parse_row_filter("wheel")


def test_missing_file(tmp_path):
    with pytest.raises(DataError, match="no such file"):
        load_dataset(tmp_path / "absent.csv")
