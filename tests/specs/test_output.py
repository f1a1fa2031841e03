"""What cannula writes is written as a plain write would: the umask's permissions, an overwritten file's own."""

import os
import stat

import pytest
from typer.testing import CliRunner

from cannula_cli.cli.app import app
from cannula_cli.specs.output import write_text_atomic
from tests.conftest import DESIGNS, ROOT


@pytest.fixture
def umask_022():
    old = os.umask(0o022)
    yield
    os.umask(old)


def mode(path):
    return stat.S_IMODE(os.stat(path).st_mode)


def test_a_new_file_gets_what_the_umask_leaves_and_an_old_one_keeps_its_mode(tmp_path, umask_022):
    fresh = write_text_atomic(tmp_path / "new.md", "text")
    plain = tmp_path / "plain.md"
    plain.write_text("text")  # the plain write the atomic one must match
    assert mode(fresh) == mode(plain) == 0o644
    kept = tmp_path / "kept.md"
    kept.write_text("old")
    os.chmod(kept, 0o640)
    write_text_atomic(kept, "new")
    assert mode(kept) == 0o640 and kept.read_text() == "new"


def test_reports_pages_data_and_saved_designs_are_readable_by_the_group_and_others(tmp_path, umask_022):
    runner = CliRunner()
    measured = tmp_path / "measured.csv"
    commands = [
        ["fk", str(DESIGNS / "webster2008.toml"), "--alpha", "0,100", "--report", "--html", "--reports-dir", str(tmp_path)],
        ["simulate", str(DESIGNS / "webster2008.toml"), str(ROOT / "examples" / "webster2008_path.csv"), "-o", str(measured)],
        ["calibrate", str(DESIGNS / "webster2008.toml"), str(ROOT / "examples" / "webster2008_measured.csv"), "--fit",
         "alpha2_offset_deg", "--save", str(tmp_path / "saved.toml"), "-q"],
    ]
    for command in commands:
        result = runner.invoke(app, command)
        assert result.exit_code == 0, result.output
    written = [p for p in tmp_path.rglob("*") if p.is_file()]
    assert {p.suffix for p in written} >= {".md", ".html", ".js", ".csv", ".toml", ".png"}
    assert {str(p.relative_to(tmp_path)): oct(mode(p)) for p in written if mode(p) != 0o644} == {}


def test_every_output_file_makes_its_folder_as_the_reports_do_and_a_folder_that_cannot_be_made_is_refused(tmp_path):
    runner = CliRunner()
    design, path = str(DESIGNS / "webster2008.toml"), str(ROOT / "examples" / "webster2008_path.csv")
    simulated = tmp_path / "new" / "deeper" / "measured.csv"
    result = runner.invoke(app, ["simulate", design, path, "-o", str(simulated), "-q"])
    assert result.exit_code == 0 and simulated.exists(), result.output
    saved = tmp_path / "out" / "saved.toml"
    result = runner.invoke(app, ["calibrate", design, str(simulated), "--fit", "alpha2_offset_deg", "--save", str(saved), "-q"])
    assert result.exit_code == 0 and saved.exists(), result.output
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    result = runner.invoke(app, ["simulate", design, path, "-o", str(blocker / "x.csv")])
    assert result.exit_code == 2 and "cannot be made" in result.output and "a_file" in result.output
