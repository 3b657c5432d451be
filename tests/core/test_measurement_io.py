import numpy as np
import pytest

from core.measurement_io import (
    MeasurementFileError,
    format_measurements_csv,
    format_plan_csv,
    parse_measurement_table,
    parse_measurements_csv,
    parse_plan_csv,
    read_measurements_csv,
    write_measurements_csv,
)
from core.measurements import Noise
from core.robot import load_example
from core.simulation import simulate_measurements

HEADER = "q1,q2,q3,q4,q5,q6,measure,value1,value2,value3,value4,value5,value6\n"


def _mixed():
    real = load_example("seed", "real")
    q = np.random.default_rng(0).uniform(-90, 90, (10, 6))
    kinds = ["x", "y", "z", "position", "pose"] * 2
    return simulate_measurements(real, q, kinds, Noise(0.02, 0.01), seed=1)


def test_round_trip_is_exact(tmp_path):
    ms = _mixed()
    path = tmp_path / "m.csv"
    write_measurements_csv(ms, path)
    back = read_measurements_csv(path)
    np.testing.assert_array_equal(back.q_deg, ms.q_deg)
    np.testing.assert_array_equal(back.kinds, ms.kinds)
    np.testing.assert_array_equal(back.values, ms.values)  # NaN padding included
    assert format_measurements_csv(back) == path.read_text()


def test_a_plan_filled_in_is_the_upload():
    """The plan's rows (ids, q, kinds; values empty) read back exactly; filled in with the
    values it parses as measurements with the plan's ids and file lines."""
    ms = _mixed()
    ids = [f"p{i:02d}" for i in range(ms.n_measurements)]
    plan = format_plan_csv(ids, ms.q_deg, ms.kinds)
    header, first = plan.splitlines()[:2]
    assert header == "id," + HEADER.strip() and first.endswith("," + "," * 5)
    table = parse_plan_csv(plan)
    assert table.ids == tuple(ids) and table.lines == tuple(range(2, 2 + len(ids)))
    np.testing.assert_array_equal(table.q_deg, ms.q_deg)
    np.testing.assert_array_equal(table.kinds, ms.kinds)
    assert np.all(np.isnan(table.values))
    with pytest.raises(MeasurementFileError, match="line 2, column 'value1': missing value"):
        parse_measurement_table(plan)
    filled = format_measurements_csv(ms, ids=ids)
    assert filled.splitlines()[0] == header
    done = parse_measurement_table(filled)
    assert done.ids == tuple(ids)
    np.testing.assert_array_equal(done.measurement_set().values, ms.values)
    np.testing.assert_array_equal(parse_measurements_csv(filled).values, ms.values)


def test_plan_ids_are_unique_and_present():
    text = "id,q1,measure,value1\na,0,x,\na,1,x,\n"
    with pytest.raises(MeasurementFileError, match="line 3, column 'id'.*first on line 2"):
        parse_plan_csv(text)
    with pytest.raises(MeasurementFileError, match="line 2, column 'id': missing id"):
        parse_plan_csv("id,q1,measure,value1\n,0,x,\n")
    with pytest.raises(MeasurementFileError, match="ids"):
        format_plan_csv(["a", "a"], np.zeros((2, 1)), "x")
    assert parse_plan_csv("q1,measure,value1\n0,x,\n1,y,2.5\n").ids == ("0", "1")


def test_written_header_and_rows_follow_the_documented_columns():
    text = format_measurements_csv(_mixed())
    lines = text.splitlines()
    assert lines[0] + "\n" == HEADER
    assert lines[1].split(",")[6] == "x" and lines[1].split(",")[8:] == [""] * 5
    assert lines[4].split(",")[6] == "position" and lines[4].split(",")[10:] == [""] * 3


def test_reads_hand_written_files_with_comments_spaces_any_order_and_semicolons():
    text = (
        "\ufeff# exported from the jig, 2026-12-13\n"
        "\n"
        " measure , Q1,q2 ,value1\n"
        "x, 10, 20, 512.25\n"
        "Z, -1.5, 0, 98\n"
    )
    ms = parse_measurements_csv(text)
    np.testing.assert_array_equal(ms.q_deg, [[10, 20], [-1.5, 0]])
    assert list(ms.kinds) == ["x", "z"]
    assert ms.value_list(0) == [512.25] and ms.value_list(1) == [98.0]
    semi = parse_measurements_csv("q1;measure;value1;value2;value3\n5;position;1;2;3\n")
    assert semi.value_list(0) == [1.0, 2.0, 3.0]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("", "no header"),
        (HEADER, "line 1: the file has a header but no measurements"),
        ("q1,q3,measure,value1\n", "line 1: joint column(s) ['q2'] missing"),
        ("q1,measure,value1,colour\n", "line 1, column 'colour': unknown column"),
        ("q1,value1\n", "line 1: the header has no 'measure' column"),
        ("q1,measure,value1,value7\n", "column 'value7': at most six"),
        ("q1,q1,measure,value1\n", "column 'q1': the column appears twice"),
        ("q1,measure,value1\n1,x,abc\n", "line 2, column 'value1': expected a number, got 'abc'"),
        ("q1,measure,value1\n1,x,nan\n", "line 2, column 'value1': expected a finite number"),
        ("q1,measure,value1\n,x,1\n", "line 2, column 'q1': missing joint reading"),
        ("q1,measure,value1\n# c\n1,w,1\n", "line 3, column 'measure': unknown measurement kind"),
        ("q1,measure,value1\n1,position,1\n", "line 2, column 'measure': 'position' needs 3"),
        (
            "q1,measure,value1,value2,value3\n1,position,1,2\n",
            "line 2, column 'value3': missing value",
        ),
        ("q1,measure,value1,value2\n1,x,1,2\n", "line 2, column 'value2': 'x' takes 1 value"),
        ("q1,measure,value1\n1,x,1,5\n", "line 2: 4 fields, but the header has 3"),
    ],
)
def test_errors_name_line_and_column(text, message):
    with pytest.raises(MeasurementFileError) as info:
        parse_measurements_csv(text)
    assert message in str(info.value)
    assert isinstance(info.value, ValueError)


def test_error_carries_line_and_column_attributes():
    with pytest.raises(MeasurementFileError) as info:
        parse_measurements_csv("q1,measure,value1\n1,x,1\n2,x,oops\n")
    assert info.value.line == 3 and info.value.column == "value1"


def test_ids_and_payload_columns_together_round_trip():
    """The merged header: an ``id`` column first and ``payload_kg`` last, read back exactly
    by the table (ids, lines, payload) and its measurement set."""
    real = load_example("seed", "real")
    q = np.random.default_rng(3).uniform(-60, 60, (4, 6))
    payload = [0.0, 2.5, 5.0, 0.0]
    ms = simulate_measurements(real, q, "position", seed=2, payload_kg=payload)
    ids = ["a", "b", "c", "d"]
    text = format_measurements_csv(ms, ids=ids)
    header = text.splitlines()[0].split(",")
    assert header[0] == "id" and header[-1] == "payload_kg"
    table = parse_measurement_table(text)
    assert table.ids == tuple(ids) and table.lines == (2, 3, 4, 5)
    np.testing.assert_array_equal(table.payload_kg, payload)
    back = table.measurement_set()
    np.testing.assert_array_equal(back.payload_kg, payload)
    np.testing.assert_array_equal(back.values, ms.values)
    assert format_measurements_csv(back, ids=list(table.ids)) == text


def test_a_plan_with_payloads_has_one_row_per_pose_and_payload():
    """K payloads per pose: K rows, ids <id>.p1 … <id>.pK, the payload_kg column read back; one
    payload per pose keeps the pose ids."""
    q = np.random.default_rng(3).uniform(-90, 90, (3, 6))
    plan = format_plan_csv(["a", "b", "c"], q, "position", payload_kg=[[0, 10]] * 3)
    assert plan.splitlines()[0].endswith(",payload_kg")
    table = parse_plan_csv(plan)
    assert table.ids == ("a.p1", "a.p2", "b.p1", "b.p2", "c.p1", "c.p2")
    np.testing.assert_array_equal(table.payload_kg, [0, 10] * 3)
    np.testing.assert_array_equal(table.q_deg, np.repeat(q, 2, axis=0))
    one = parse_plan_csv(format_plan_csv(["a", "b", "c"], q, "x", payload_kg=[[5], [0], [2.5]]))
    assert one.ids == ("a", "b", "c")
    np.testing.assert_array_equal(one.payload_kg, [5, 0, 2.5])
    for bad in ([[1, 2], [1], [3, 4]], [[-1]] * 3, [[float("nan")]] * 3, [[1]] * 2):
        with pytest.raises(MeasurementFileError, match="payload_kg"):
            format_plan_csv(["a", "b", "c"], q, "x", payload_kg=bad)
