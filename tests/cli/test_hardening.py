"""Bad, hostile or careless input: a clear exit 2 naming what is wrong, never a traceback, nothing written
outside the reports folder, no user file lost."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st
from typer.testing import CliRunner

from cannula_cli.cli.app import app
from cannula_cli.specs.errors import SpecError
from cannula_cli.specs.loading import load_design
from cannula_cli.specs.measurements import read_measurements
from tests.conftest import DESIGNS, ROOT

runner = CliRunner()
WEBSTER_TEXT = (DESIGNS / "webster2008.toml").read_text()
MEASURED = ROOT / "examples" / "webster2008_measured.csv"


def run(*args, cwd=None):
    previous = os.getcwd()
    if cwd is not None:
        os.chdir(cwd)
    try:
        return runner.invoke(app, [str(a) for a in args])
    finally:
        os.chdir(previous)


def design_file(tmp_path, text=WEBSTER_TEXT, name="d.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def assert_refused(result, *words):
    assert result.exit_code == 2, result.output
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)
    for word in words:
        assert word in result.stderr, result.stderr


@pytest.mark.parametrize("old, new, words", [
    ("od_mm = 2.39", "od_mm = 1e308", ["od_mm", "less than or equal to 100"]),
    ("od_mm = 1.60", "od_mm = 1e-300", ["od_mm", "greater than or equal to 0.01"]),
    ("length_mm = 85.0", "length_mm = inf", ["length_mm"]),
    ("curvature_per_mm = 0.0138", "curvature_per_mm = 1e308", ["curvature_per_mm"]),
    ("rho_mm = [[30.0, 30.0], [40.0, 100.0]]", "rho_mm = [[30.0, 30.0], [40.0, 1e308]]", ["limits.rho_mm", "within +-10000"]),
    ("tolerance = { od_mm = 0.0254, id_mm", "tolerance = { od_mm = 5.0, id_mm", ["tolerance.od_mm", "above 0"]),
    ('measurements = []', 'measurements = ["/etc/passwd"]', ["measurements", "relative to the design file's folder"]),
])
def test_absurd_values_are_refused_at_the_boundary(tmp_path, old, new, words):
    text = WEBSTER_TEXT if old != "measurements = []" else WEBSTER_TEXT.replace('name = "webster2008"', 'name = "webster2008"\nmeasurements = []')
    path = design_file(tmp_path, text.replace(old, new, 1))
    assert_refused(run("check", path), str(path), *words)


def test_a_design_name_cannot_write_outside_the_reports_folder(tmp_path):
    path = design_file(tmp_path, WEBSTER_TEXT.replace('name = "webster2008"', 'name = "../../pwned"'))
    result = run("fk", path, "--report", "--reports-dir", tmp_path / "reports", cwd=tmp_path)
    assert result.exit_code == 0, result.output
    written = [p for p in tmp_path.rglob("*") if p.is_file() and p.suffix in (".md", ".png")]
    assert written and all((tmp_path / "reports") in p.parents for p in written)


def test_markup_in_a_name_is_printed_as_written(tmp_path):
    path = design_file(tmp_path, WEBSTER_TEXT.replace('name = "webster2008"', 'name = "proto [/bold] [red]x"'))
    result = run("fk", path)
    assert result.exit_code == 0, result.output
    assert "proto [/bold] [red]x" in result.stdout


@pytest.mark.parametrize("args, words", [
    (["fk", "{design}", "--plot", "{design}/under/shape.png"], ["--plot", "cannot be made", "is not a writable folder"]),
    (["fk", "{design}", "--plot", "{tmp}"], ["--plot", "is a folder"]),
    (["fk", "{design}", "--plot", "{tmp}/w.toml"], ["--plot", "ending in .png"]),
    (["fk", "{design}", "--report", "--reports-dir", "{design}"], ["--reports-dir", "is a file"]),
    (["calibrate", "{design}", "{measured}", "--save", "{measured}"], ["--save", "ending in .toml"]),
    (["plan", "{design}", "--effects", "lengths", "--budget", "2", "--out", "{design}"], ["--out", "ending in .csv"]),
    (["simulate", "{design}", "{measured}", "-o", "{measured}"], ["--out", "a file this command reads"]),
    (["fk", "{design}", "--csv", "{design}"], ["--csv", "ending in .csv"]),
    (["diagnose", "{design}", "{measured}", "--suggest", "1", "--plan-out", "{design}"], ["--plan-out", "ending in .csv"]),
    (["diagnose", "{design}", "{measured}", "--suggest", "1", "--plan-out", "{measured}"], ["--plan-out", "a file this command reads"]),
    (["diagnose", "{design}", "{measured}", "--save", "{measured}/under/d.toml"], ["--save", "cannot be made"]),
])
def test_output_paths_are_checked_before_the_work(tmp_path, args, words):
    design = design_file(tmp_path)
    measured = tmp_path / "m.csv"
    measured.write_text(MEASURED.read_text())
    before = {p: p.read_bytes() for p in (design, measured)}
    filled = [a.format(design=design, measured=measured, tmp=tmp_path) for a in args]
    assert_refused(run(*filled), *words)
    assert {p: p.read_bytes() for p in (design, measured)} == before


def test_saving_over_the_design_keeps_a_backup_and_writes_atomically(tmp_path):
    design = design_file(tmp_path)
    original = design.read_text()
    result = run("calibrate", design, MEASURED, "--fit", "alpha2_offset_deg", "--loss", "least_squares", "--save", design)
    assert result.exit_code == 0, result.output
    assert (tmp_path / "d.toml.bak").read_text() == original
    assert "[calibration]" in design.read_text() and load_design(design).calibration is not None
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".d.toml")]  # no temporary file left


def test_json_is_strict(tmp_path):
    result = run("fk", design_file(tmp_path), "--alpha", "0,200", "--json")
    assert result.exit_code == 0
    json.loads(result.stdout, parse_constant=lambda c: pytest.fail(f"non-finite number {c} in JSON"))


def test_the_pre_commit_hook_file_is_valid():
    yaml = pytest.importorskip("yaml")
    hooks = yaml.safe_load((ROOT / ".pre-commit-hooks.yaml").read_text())
    assert hooks[0]["id"] == "cannula-check" and hooks[0]["entry"] == "cannula check"
    assert {"name", "description", "language", "files"} <= set(hooks[0])


def test_commands_run_without_a_writable_home_or_cache(tmp_path):
    """A locked-down runner: HOME unwritable and the compile cache pointed at a place that cannot exist."""
    env = {**os.environ, "HOME": "/nonexistent", "NUMBA_CACHE_DIR": "/dev/null/cache"}
    for args in (["check", str(DESIGNS / "webster2008.toml")], ["fk", str(DESIGNS / "webster2008.toml"), "--json"]):
        done = subprocess.run([sys.executable, "-m", "cannula_cli", *args], env=env, capture_output=True, text=True,
                              timeout=300, cwd=tmp_path)
        assert done.returncode == 0, done.stderr
        assert "Traceback" not in done.stderr
        assert done.stdout.strip()  # the command ran (a module that only defines the app would print nothing)


def test_no_compile_cache_when_no_folder_is_writable(monkeypatch):
    from cannula_cli.core import compile_cache

    monkeypatch.setenv("NUMBA_CACHE_DIR", "/dev/null/cache")
    assert compile_cache.choose_folder() is None


def test_the_compile_cache_folder_follows_every_core_source_file(monkeypatch, tmp_path):
    """Numba would keep a kernel's cached code when a kernel it calls changes in another file: the folder is
    named by a digest of every core source file, so an edit of any one starts a fresh cache."""
    from cannula_cli.core import compile_cache

    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    copy = tmp_path / "core"
    for path in compile_cache.CORE.rglob("*.py"):
        (copy / path.relative_to(compile_cache.CORE)).parent.mkdir(parents=True, exist_ok=True)
        (copy / path.relative_to(compile_cache.CORE)).write_bytes(path.read_bytes())
    monkeypatch.setattr(compile_cache, "CORE", copy)
    before = compile_cache.source_digest()
    assert before == compile_cache.source_digest()
    callee = copy / "compiled_transmission.py"
    callee.write_text(callee.read_text() + "\n# an edit\n")
    assert compile_cache.source_digest() != before
    folder = compile_cache.choose_folder()
    assert folder.name == f"numba-{compile_cache.source_digest()}" and not compile_cache.is_warm(folder)
    assert compile_cache.choose_folder() == folder  # a process started from this one uses the same folder


def test_a_cold_compile_cache_is_announced_and_a_warm_one_is_not(tmp_path):
    """Loading the kernels with no compiled code in this version's cache folder tells the hook (the command line
    prints a note); once numba's index files are there it does not."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    probe = ("from cannula_cli.core import compile_cache\n"
             "compile_cache.on_first_compile = lambda: print('cold')\n"
             "from cannula_cli.core import compiled\n"
             "print(compiled.CACHE_FOLDER)\n")
    first = subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True, text=True, timeout=120)
    assert first.returncode == 0, first.stderr
    said, folder = first.stdout.splitlines()
    assert said == "cold"
    (Path(folder) / "kernel.nbi").write_bytes(b"")  # what numba leaves after a compile
    second = subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True, text=True, timeout=120)
    assert second.stdout.splitlines() == [folder]


@pytest.mark.slow
def test_a_first_compile_is_announced_on_stderr_once(tmp_path):
    """A fresh cache: the command says on stderr that it compiles its kernels (the rod model's, 20 s); the next
    run is silent."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    notes = []
    for _ in range(2):
        done = subprocess.run([sys.executable, "-m", "cannula_cli", "fk", str(DESIGNS / "webster2008.toml"),
                               "--alpha", "0,200", "--model", "distributed", "--json"], env=env, capture_output=True,
                              text=True, timeout=600, cwd=tmp_path)
        assert done.returncode == 0, done.stderr
        notes.append([line for line in done.stderr.splitlines() if "compiling" in line])
    assert len(notes[0]) == 1 and notes[1] == []


# --- fuzz: random edits of a good design file and a good measurement file -------------------------------

DESIGN_LINES = WEBSTER_TEXT.splitlines()
MEASUREMENT_LINES = MEASURED.read_text().splitlines()[:40]
JUNK = st.sampled_from(["", "nan", "inf", "-inf", "1e308", "-1e308", "1e-300", "0", "-1", "[/bold]", "\x00", "é", '"x"',
                        "[1, 2]", "{ a = 1 }", "=", ",", "\ufeff", "999999999999999999999", "tip", "s=-3", "end9", "true"])


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(line=st.integers(0, len(DESIGN_LINES) - 1), junk=JUNK, keep_key=st.booleans())
def test_fuzzed_design_files_never_give_a_traceback(tmp_path, line, junk, keep_key):
    lines = list(DESIGN_LINES)
    key = lines[line].split("=")[0] if "=" in lines[line] and keep_key else ""
    lines[line] = f"{key}= {junk}" if key else junk
    path = tmp_path / "fuzzed.toml"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8", errors="surrogatepass")
    result = runner.invoke(app, ["check", str(path)])
    assert result.exit_code in (0, 1, 2), result.output
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(row=st.integers(0, len(MEASUREMENT_LINES) - 1), column=st.integers(0, 12), junk=JUNK)
def test_fuzzed_measurement_files_are_read_or_refused(tmp_path, row, column, junk):
    design = load_design(DESIGNS / "webster2008.toml")
    lines = [line.split(",") for line in MEASUREMENT_LINES]
    if column < len(lines[row]):
        lines[row][column] = junk
    else:
        lines[row].append(junk)
    path = tmp_path / "fuzzed.csv"
    path.write_text("\n".join(",".join(cells) for cells in lines) + "\n", encoding="utf-8")
    try:
        data = read_measurements(design, path)
    except SpecError as exc:
        assert str(path) in str(exc)
    else:
        assert len(data.markers) >= 1


def test_identical_snap_rows_give_no_interval(tmp_path):
    path = tmp_path / "snaps.csv"
    path.write_text("l2_mm,alpha2_snap_deg\n60,250\n60,250\n")
    assert_refused(run("bifurcation", DESIGNS / "webster2008.toml", "--fit", path), str(path), "rows are identical")


def test_duplicated_csv_columns_are_refused(tmp_path):
    path = tmp_path / "m.csv"
    path.write_text("config,rho1_mm,alpha1_deg,rho2_mm,alpha2_deg,marker,x_mm,y_mm,z_mm,x_mm\n0,30,0,40,0,tip,1,2,3,9\n")
    assert_refused(run("calibrate", DESIGNS / "webster2008.toml", path), "column 'x_mm' appears 2 times")


@pytest.mark.slow
def test_long_work_says_what_it_does_on_stderr_even_with_json_and_quiet_silences_it():
    import subprocess
    import sys

    args = [sys.executable, "-m", "cannula_cli", "tolerance", str(DESIGNS / "webster2008.toml"), "--samples", "1000",
            "--tip-samples", "5", "--json"]
    loud = subprocess.run(args, capture_output=True, text=True)
    assert loud.returncode == 0, loud.stderr
    json.loads(loud.stdout)  # stdout stays one JSON document
    lines = loud.stderr.splitlines()
    assert lines[0] == "cannula tolerance: first order (eq. 13)" and any("tip spread" in line for line in lines)
    quiet = subprocess.run(args + ["--quiet"], capture_output=True, text=True)
    assert quiet.returncode == 0 and quiet.stderr == ""


@pytest.mark.parametrize("args", [
    ["tolerance", str(DESIGNS / "three_tube.toml"), "--samples", "500", "--tip-samples", "0", "--quiet"],
    ["fk", str(DESIGNS / "three_tube.toml"), "--jacobian"],
    ["ik", str(DESIGNS / "webster2008.toml"), "--target", "48.93,20.51,124.81", "--starts", "1", "--quiet"],
], ids=["tolerance", "fk", "ik"])
def test_tables_fold_at_80_columns_instead_of_cutting_names(args):
    result = CliRunner().invoke(app, args, env={"COLUMNS": "80"})
    assert result.exit_code == 0, result.output
    assert "\u2026" not in result.stdout  # rich's ellipsis: a cut value
    assert max(len(line) for line in result.stdout.splitlines()) <= 80
