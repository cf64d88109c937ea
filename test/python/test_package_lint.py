"""catkin_lint finds no problem in the package (the same check as `catkin_lint .`)."""
import os
import subprocess

from conftest import REPO


def test_catkin_lint_is_clean(tmp_path):
    # catkin_lint wants the folder name to be the package name.
    link = tmp_path / "uwb_novelty_ekf"
    os.symlink(REPO, link)
    proc = subprocess.run(["catkin_lint", str(link)], capture_output=True, text=True,
                          env=dict(os.environ, PATH="/usr/bin:" + os.environ.get("PATH", "")))
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out
    assert "found 0 problems" in out, out
