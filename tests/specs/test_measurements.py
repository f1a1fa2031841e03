"""Measurement CSV validation (docs/formats.md): every bad input named with file, line and field."""

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from cannula_cli.specs.errors import SpecError
from cannula_cli.specs.measurements import read_measurements
from tests.conftest import ROOT

HEADER = "config,rho1_mm,alpha1_deg,rho2_mm,alpha2_deg,marker,x_mm,y_mm,z_mm"
GOOD = [
    "0,30,0,40,0,tip,1,2,3",
    "0,30,0,40,0,end1,1,2,3",
    "0,30,0,40,0,s=15,0,0,15",
    ",30,0,40,0,,,,",
    "1,30,0,78,20,tip,4,5,6",
]


def write(tmp_path, lines, header=HEADER):
    path = tmp_path / "m.csv"
    path.write_text("\n".join([header] + lines) + "\n")
    return path


def test_a_good_file_gives_configurations_waypoints_and_markers(webster_design, tmp_path):
    data = read_measurements(webster_design, write(tmp_path, GOOD))
    assert data.labels == ["0", "waypoint (line 5)", "1"]
    assert data.measured.tolist() == [True, False, True]
    assert [m.name for m in data.markers] == ["tip", "end1", "s=15", "tip"]
    assert data.point_waypoint.tolist() == [0, 0, 0, 2]
    assert data.point_line.tolist() == [2, 3, 4, 6]
    assert data.markers[0].tube == 1 and data.markers[1].tube == 0 and data.markers[2].s_mm == 15.0


@pytest.mark.parametrize("lines, header, expected", [
    (GOOD, "config,rho1_mm,alpha1_deg,rho2_mm,alpha2_deg,marker,x_mm,y_mm", ":1: header: missing columns ['z_mm']"),
    (GOOD, HEADER + ",note", ":1: header: unknown columns ['note']"),
    (["0,30,0,40,0,30,0,tip,1,2,3"], "config,rho1_mm,alpha1_deg,rho2_mm,alpha2_deg,rho3_mm,alpha3_deg,marker,x_mm,y_mm,z_mm",
     "joint columns for 3 tube(s) but the design has 2"),
    (["0,30,0,forty,0,tip,1,2,3"], HEADER, ":2: rho2_mm: 'forty' is not a finite number"),
    (["0,30,0,40,0,tip,nan,2,3"], HEADER, ":2: x_mm: 'nan' is not a finite number"),
    (["0,30,0,40,0,tip,1,inf,3"], HEADER, ":2: y_mm: 'inf' is not a finite number"),
    (["0,30,0,40,0,tip,1,2,"], HEADER, ":2: z_mm: is empty"),
    (["0,30,0,40,0,elbow,1,2,3"], HEADER, ":2: marker: unknown marker 'elbow'; expected tip, tool, end1..end2 or s=<arc length in mm>"),
    (["0,30,0,40,0,end3,1,2,3"], HEADER, ":2: marker: marker 'end3' names tube 3, but the design has tubes 1..2"),
    (["0,30,0,40,0,s=400,1,2,3"], HEADER, ":2: marker: 's=400' lies beyond the robot, whose distal end is at s = 125 mm"),
    (["0,30,0,40,0,tip,1,2,3", "1,30,0,40,20,tip,1,2,3", "0,30,0,40,10,end1,1,2,3"], HEADER,
     ":4: config: '0' was used earlier with other joint values"),
    (["0,30,0,40,0,,1,2,3"], HEADER, ":2: marker: is empty but the row has positions"),
    (["0,30,0,200,0,tip,1,2,3"], HEADER, ":2: rho2_mm: tube 2 (wire): 200 is outside the joint limits [40, 100]"),
    (["0,30,0,40,0,tip,1,2,3,4"], HEADER, ":2: row: has 10 cells; the header has 9"),
    ([",30,0,40,0,,,,"], HEADER, "no measured points in the file"),
])
def test_bad_files_are_refused_with_file_line_and_field(webster_design, tmp_path, lines, header, expected):
    path = write(tmp_path, lines, header)
    with pytest.raises(SpecError) as info:
        read_measurements(webster_design, path)
    assert expected in str(info.value)
    assert str(path) in str(info.value)


def test_skipping_bad_rows_lists_each_one(webster_design, tmp_path):
    lines = GOOD + ["1,30,0,78,20,end1,x,5,6", "1,30,0,78,20,elbow,4,5,6", "1,30,0,78,21,tip,4,5,6"]
    data = read_measurements(webster_design, write(tmp_path, lines), skip_bad_rows=True)
    assert len(data.markers) == 4
    assert [(p.line, p.field) for p in data.skipped] == [(7, "x_mm"), (8, "marker"), (9, "config")]


def test_an_exact_copy_of_a_row_is_kept_as_a_repeat_with_a_warning(webster_design, tmp_path):
    data = read_measurements(webster_design, write(tmp_path, ["0,30,0,40,0,tip,1,2,3", "0,30,0,40,0,tip,1,2,3"]))
    assert len(data.markers) == 2
    assert [(w.line, w.field) for w in data.warnings] == [(3, "marker")]
    assert "repeats line 2 exactly" in data.warnings[0].message


def test_a_missing_file_is_named(webster_design, tmp_path):
    with pytest.raises(SpecError, match="no such file"):
        read_measurements(webster_design, tmp_path / "absent.csv")


LAB_HEADER = HEADER + ",qw,qx,qy,qz,sigma_mm,session,valid"


def test_lab_columns_are_read(webster_design, tmp_path):
    lines = [
        "0,30,0,40,0,tip,1,2,3,1,0,0,0,0.2,day1,true",
        "0,30,0,40,0,tip,1.1,2,3,,,,,,day1,1",
        "0,30,0,40,0,tool,5,2,3,0.7071068,0,0.7071068,0,,day1,false",
        "0,30,0,40,0,end1,1,2,3,,,,,,day2,0",
        "0,30,0,40,0,end1,1,2,4,,,,,,day2,true",
    ]
    data = read_measurements(webster_design, write(tmp_path, lines, LAB_HEADER))
    assert data.sessions == ["day1", "day2"]
    assert data.point_session.tolist() == [0, 0, 1]
    assert [m.name for m in data.markers] == ["tip", "tip", "end1"]
    assert data.has_orientation.tolist() == [True, False, False]
    assert data.sigma_mm[0] == 0.2 and np.isnan(data.sigma_mm[1])
    # invalid rows are left out and listed; their configuration stays on the path
    assert [(p.line, p.field) for p in data.skipped] == [(4, "valid"), (5, "valid")]
    assert data.labels == ["0", "0"]  # the same label in two sessions is two visits


@pytest.mark.parametrize("line, expected", [
    ("0,30,0,40,0,tip,1,2,3,1,0,0,,,,", ":2: qw,qx,qy,qz: qz='': an orientation needs four finite numbers"),
    ("0,30,0,40,0,tip,1,2,3,2,0,0,0,,,", ":2: qw,qx,qy,qz: has norm 2; expected a unit quaternion"),
    ("0,30,0,40,0,tip,1,2,3,,,,,-0.1,,", ":2: sigma_mm: '-0.1': expected a position uncertainty > 0 mm"),
    ("0,30,0,40,0,tip,1,2,3,,,,,nan,a,1", ":2: sigma_mm: 'nan': expected a position uncertainty > 0 mm"),
    ("0,30,0,40,0,tip,1,2,3,,,,,,a,maybe", ":2: valid: 'maybe': expected true or false (1 or 0)"),
    ("0,30,0,40,0,tip,1,2,3,,,,,,,1", ":2: session: is empty; the file has a session column"),
    (",30,0,40,0,,,,,1,0,0,0,,,", ":2: marker: is empty (a waypoint) but the row has an orientation"),
])
def test_bad_lab_columns_are_refused_with_line_and_column(webster_design, tmp_path, line, expected):
    path = write(tmp_path, [line], LAB_HEADER)
    with pytest.raises(SpecError) as info:
        read_measurements(webster_design, path)
    assert expected in str(info.value)


@pytest.mark.parametrize("header, expected", [
    (HEADER + ",qw,qx", ":1: header: has ['qw', 'qx'] but not ['qy', 'qz']"),
    (HEADER + ",x_mm", ":1: header: column 'x_mm' appears 2 times"),
])
def test_bad_lab_headers_are_refused(webster_design, tmp_path, header, expected):
    with pytest.raises(SpecError) as info:
        read_measurements(webster_design, write(tmp_path, ["0,30,0,40,0,tip,1,2,3,1,0"], header))
    assert expected in str(info.value)


def test_bad_rows_of_one_configuration_are_reported_once_with_a_count(webster_design, tmp_path):
    lines = [f"far,30,0,200,0,{m},1,2,3" for m in ("tip", "end1", "s=15")] + ["0,30,0,40,0,tip,1,2,3"]
    with pytest.raises(SpecError) as info:
        read_measurements(webster_design, write(tmp_path, lines))
    text = str(info.value)
    assert text.count("outside the joint limits") == 1
    assert "(3 rows of configuration 'far': lines 2, 3, 4)" in text


def test_rows_outside_the_joint_limits_can_be_kept_with_one_warning_each(webster_design, tmp_path):
    lines = [f"far,30,0,120,0,{m},1,2,3" for m in ("tip", "end1")] + ["0,30,0,40,0,tip,1,2,3"]
    data = read_measurements(webster_design, write(tmp_path, lines), allow_outside_limits=True)
    assert len(data.markers) == 3
    assert len(data.warnings) == 1 and "outside the joint limits" in data.warnings[0].message
    # outside the reachable joint space stays an error
    with pytest.raises(SpecError, match="not reachable"):
        read_measurements(webster_design, write(tmp_path, ["x,30,0,20,0,tip,1,2,3"]), allow_outside_limits=True)


def test_excel_byte_order_mark_and_bad_encodings(webster_design, tmp_path):
    path = tmp_path / "bom.csv"
    path.write_bytes(("\ufeff" + HEADER + "\n0,30,0,40,0,tip,1,2,3\n").encode("utf-8"))
    assert len(read_measurements(webster_design, path).markers) == 1
    path.write_bytes((HEADER + "\n0,30,0,40,0,tip,1,2,3\n").encode("utf-16"))
    with pytest.raises(SpecError, match="is not UTF-8"):
        read_measurements(webster_design, path)


def _lab_file_in_other_units(tmp_path, column_scale: dict[str, float]):
    """The bundled example file with some columns converted, as a rig's export might be."""
    lines = (ROOT / "examples" / "webster2008_measured.csv").read_text().splitlines()
    header = lines[0].split(",")
    rows = []
    for line in lines[1:]:
        cells = line.split(",")
        for name, scale in column_scale.items():
            k = header.index(name)
            cells[k] = repr(float(cells[k]) * scale)
        rows.append(",".join(cells))
    return write(tmp_path, rows, header=lines[0])


@pytest.mark.parametrize("scales, words", [
    ({"alpha1_deg": np.pi / 180, "alpha2_deg": np.pi / 180}, ["alpha<i>_deg", "look like radians", "57.296"]),
    ({"x_mm": 1e-3, "y_mm": 1e-3, "z_mm": 1e-3}, ["x_mm,y_mm,z_mm", "look like metres", "multiply by 1000"]),
])
def test_radians_and_metres_are_refused_with_their_fix_or_read_as_written_when_asked(webster_design, tmp_path, scales, words):
    path = _lab_file_in_other_units(tmp_path, scales)
    with pytest.raises(SpecError) as refused:
        read_measurements(webster_design, path)
    text = str(refused.value)
    assert str(path) in text and "--units-as-written" in text
    for word in words:
        assert word in text
    data = read_measurements(webster_design, path, units_as_written=True)
    kept = " ".join(w.message for w in data.warnings)
    assert words[1] in kept and "read as written (--units-as-written)" in kept
    original = read_measurements(webster_design, ROOT / "examples" / "webster2008_measured.csv")
    assert original.warnings == []
    column = next(iter(scales))
    if column.startswith("alpha"):  # nothing converted behind the user's back
        np.testing.assert_allclose(data.alpha_deg, original.alpha_deg * np.pi / 180)
    else:
        np.testing.assert_allclose(data.position_mm, original.position_mm * 1e-3)


def test_a_single_configuration_measured_again_and_again_is_not_taken_for_metres(webster_design, tmp_path):
    lines = [f"still,30,0,70,45,tip,{10 + 0.05 * k},{-20 - 0.03 * k},{300 + 0.02 * k}" for k in range(20)]
    assert read_measurements(webster_design, write(tmp_path, lines)).warnings == []


def test_translations_in_metres_are_named_before_the_joint_limits_they_break(webster_design, tmp_path):
    lines = [f"c{k},0.03,{10 * k},{0.04 + 0.002 * k},{10 * k},tip,{k},2,300" for k in range(25)]
    with pytest.raises(SpecError) as refused:
        read_measurements(webster_design, write(tmp_path, lines))
    problems = refused.value.problems
    assert "look like metres" in problems[0].message and "multiply by 1000" in problems[0].message
    assert len(problems) <= 6
    assert "--skip-bad-rows would leave nothing" in problems[-1].message
    ok = read_measurements(webster_design, write(tmp_path, ["0,30,0,40,0,tip,1,2,3", "1,30,0,40,90,tip,30,2,60"]))
    assert ok.warnings == []


def _read_both(design, path, monkeypatch, **options):
    """The file read column by column (``read_clean``) where it can be and row by row: each result or error."""
    from cannula_cli.specs import measurements

    def outcome():
        try:
            return read_measurements(design, path, **options)
        except SpecError as exc:
            return exc.lines()

    taken = []
    original = measurements.read_clean
    monkeypatch.setattr(measurements, "read_clean", lambda *a, **k: taken.append(original(*a, **k)) or taken[-1])
    fast = outcome()
    monkeypatch.setattr(measurements, "read_clean", lambda *a, **k: None)
    slow = outcome()
    return fast, slow, bool(taken) and taken[-1] is not None


def _same(a, b) -> bool:
    if isinstance(a, list) or isinstance(b, list):
        return a == b
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            if not (x.shape == y.shape and x.dtype.kind == y.dtype.kind and np.array_equal(x, y, equal_nan=True)):
                return False
        elif x != y:
            return False
    return True


@pytest.mark.parametrize("design_name, example", [
    ("webster2008", "webster2008_measured.csv"), ("webster2008", "gear_ratio_measured.csv"),
    ("three_tube", "three_tube_tracked.csv")])
def test_a_plain_file_is_read_column_by_column_as_row_by_row(monkeypatch, design_name, example):
    """The bundled measurement files take the column-by-column reader, which gives what the row-by-row
    reader gives, field by field."""
    from cannula_cli.specs.loading import load_design
    from tests.conftest import DESIGNS, ROOT

    fast, slow, taken = _read_both(load_design(DESIGNS / f"{design_name}.toml"), ROOT / "examples" / example, monkeypatch)
    assert taken and _same(fast, slow)


CELLS = {
    "config": ["a", "b", "c", ""],
    "rho1_mm": ["30", "30.0", " 30", "31", "x"],
    "alpha1_deg": ["0", "10", "-180", "200", "1e500", "1_0"],
    "rho2_mm": ["40", "60", "99.5", "101", "10"],
    "alpha2_deg": ["0", "90", "-360", "nan"],
    "marker": ["tip", "end1", "s=15", "s=15.0", " tip", "s=500", "end3", ""],
    "x_mm": ["1", "2.5", "-3e2", ""],
    "q": [("", "", "", ""), ("1", "0", "0", "0"), ("0.5", "0.5", "0.5", "0.5"), ("1", "0", "", "0"), ("2", "0", "0", "0")],
    "sigma_mm": ["", "0.1", "0.05", "0", "-1"],
    "session": ["day1", "day2", "day1 ", ""],
    "valid": ["true", "1", "TRUE", "0", "maybe"],
}


@settings(max_examples=150, deadline=None)
@given(rows=st.lists(st.tuples(*[st.integers(0, 5)] * 11, st.booleans()), min_size=1, max_size=12),
       optional=st.sets(st.sampled_from(["q", "sigma_mm", "session", "valid"])), clean=st.booleans())
def test_any_file_reads_column_by_column_as_row_by_row(rows, optional, clean):
    """Files drawn from cells that are good, odd but good (spaces, 30.0 for 30, s=15.0, TRUE) and bad (text,
    infinities, partial and non-unit quaternions, labels reused with other joints, points beyond the robot,
    outside the limits), rows repeated exactly: the column-by-column reader gives what the row-by-row one
    does, result or error, with and without --skip-bad-rows and --allow-outside-limits. Drawn ``clean``, only
    each column's first three cells, a label with its own joint values: the column-by-column reader then takes
    many files itself."""
    import tempfile
    from pathlib import Path

    from cannula_cli.specs.loading import load_design
    from tests.conftest import DESIGNS

    design = load_design(DESIGNS / "webster2008.toml")
    header = ["config", "rho1_mm", "alpha1_deg", "rho2_mm", "alpha2_deg", "marker", "x_mm", "y_mm", "z_mm"]
    header += (["qw", "qx", "qy", "qz"] if "q" in optional else []) + [c for c in ("sigma_mm", "session", "valid") if c in optional]
    lines = []
    for *picks, repeat in rows:
        pick = dict(zip(list(CELLS), picks))
        if clean:  # a label keeps its joint values
            pick.update({name: pick["config"] for name in ("rho1_mm", "alpha1_deg", "rho2_mm", "alpha2_deg")})
        cell = {name: CELLS[name][pick[name] % (3 if clean else len(CELLS[name]))] for name in CELLS}
        x = cell["x_mm"]
        line = [cell["config"], cell["rho1_mm"], cell["alpha1_deg"], cell["rho2_mm"], cell["alpha2_deg"], cell["marker"],
                x, x, x] + (list(cell["q"]) if "q" in optional else [])
        line += [cell[c] for c in ("sigma_mm", "session", "valid") if c in optional]
        lines += [",".join(line)] * (2 if repeat else 1)
    with tempfile.TemporaryDirectory() as folder, pytest.MonkeyPatch.context() as monkeypatch:
        path = Path(folder) / "drawn.csv"
        path.write_text("\n".join([",".join(header)] + lines) + "\n")
        for options in ({}, {"skip_bad_rows": True}, {"allow_outside_limits": True}):
            fast, slow, taken = _read_both(design, path, monkeypatch, **options)
            assert _same(fast, slow), (options, fast, slow)
            READS_TAKEN.append(taken)


READS_TAKEN: list[bool] = []  # whether each drawn file took the column-by-column reader


def test_the_drawn_files_take_both_readers():
    """The draws above exercise both readers: some files column by column, some row by row (run after them)."""
    if not READS_TAKEN:
        pytest.skip("the drawn files' test did not run")
    assert 0.1 < np.mean(READS_TAKEN) < 0.9
