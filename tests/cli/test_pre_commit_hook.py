"""The shipped pre-commit hook works as another repository would use it: `pre-commit try-repo` (slow: it builds
the hook's own environment)."""

import shutil
import subprocess
import sys

import pytest

from tests.conftest import DESIGNS, ROOT

pytestmark = pytest.mark.slow


def run(args, cwd, env=None):
    return subprocess.run(args, cwd=cwd, capture_output=True, text=True, env=env, timeout=900)


@pytest.fixture(scope="module")
def scratch_repository(tmp_path_factory):
    pytest.importorskip("pre_commit")
    if shutil.which("git") is None:
        pytest.skip("git is not installed")
    if run(["git", "status", "--porcelain"], ROOT).stdout.strip():
        pytest.skip("try-repo runs the committed hook; this checkout has uncommitted changes")
    root = tmp_path_factory.mktemp("scratch")
    (root / "designs").mkdir()
    shutil.copy(DESIGNS / "webster2008.toml", root / "designs" / "good.toml")
    run(["git", "init", "-q"], root)
    run(["git", "add", "-A"], root)
    run(["git", "-c", "user.email=ci@example.org", "-c", "user.name=ci", "commit", "-qm", "designs"], root)
    return root


def try_repo(root, home):
    import os

    env = {**os.environ, "PRE_COMMIT_HOME": str(home)}
    return run([sys.executable, "-m", "pre_commit", "try-repo", str(ROOT), "cannula-check", "--all-files"], root, env)


def test_the_hook_passes_a_good_design_and_fails_a_broken_one(scratch_repository, tmp_path_factory):
    home = tmp_path_factory.mktemp("pre_commit_home")
    result = try_repo(scratch_repository, home)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "Passed" in result.stdout
    broken = (DESIGNS / "webster2008.toml").read_text().replace("min_clearance_mm = 0.05", "min_clearance_mm = 0.5")
    (scratch_repository / "designs" / "tight.toml").write_text(broken)
    run(["git", "add", "-A"], scratch_repository)
    result = try_repo(scratch_repository, home)
    assert result.returncode == 1
    assert "tight.toml" in result.stdout and "clearance" in result.stdout
