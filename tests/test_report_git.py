"""benchmarks/_report.git_state: the commit of a run's tree and the tracked files that differ from it."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import _report  # noqa: E402


@pytest.mark.skipif(shutil.which("git") is None, reason="needs git")
def test_git_state_names_the_head_and_the_files_changed_since(tmp_path):
    def git(*args):
        subprocess.run(["git", "-c", "user.name=t", "-c", "user.email=t@t", *args], cwd=tmp_path, check=True,
                       capture_output=True)

    assert _report.git_state(tmp_path) == {"git_commit": None, "git_modified": []}  # not a repository
    git("init", "-q")
    for name in ("a.py", "b.py", "c.py"):
        (tmp_path / name).write_text("x = 1\n")
    git("add", ".")
    git("commit", "-qm", "first")
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=tmp_path, capture_output=True, text=True).stdout.strip()
    assert _report.git_state(tmp_path) == {"git_commit": head, "git_modified": []}
    (tmp_path / "b.py").write_text("x = 2\n")
    (tmp_path / "c.py").write_text("x = 3\n")
    (tmp_path / "new.py").write_text("untracked\n")
    assert _report.git_state(tmp_path) == {"git_commit": head, "git_modified": ["b.py", "c.py"]}
    assert _report.git_state(tmp_path, listed=1)["git_modified"] == ["b.py", "... and 1 more"]
