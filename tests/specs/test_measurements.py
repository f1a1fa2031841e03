"""Measurement CSV validation (docs/formats.md): every bad input named with file, line and field."""

import numpy as np
import pytest

from cannula_cli.specs.errors import SpecError
from cannula_cli.specs.measurements import read_measurements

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


def test_radians_and_metres_are_suspected_and_said(webster_design, tmp_path):
    lines = [f"a{k},30,0,40,{a},tip,{0.1 + 0.01 * k},0.02,0.11" for k, a in enumerate((0.0, 0.5, 1.0, 2.0, 3.0))]
    data = read_measurements(webster_design, write(tmp_path, lines))
    words = " ".join(w.message for w in data.warnings)
    assert "look like radians" in words and "look like metres" in words
    ok = read_measurements(webster_design, write(tmp_path, ["0,30,0,40,0,tip,1,2,3", "1,30,0,40,90,tip,30,2,60"]))
    assert ok.warnings == []
