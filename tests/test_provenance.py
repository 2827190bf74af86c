"""What provenance.json says made an output."""

import shutil
import subprocess
from pathlib import Path

import pytest

from learning.infra.provenance import PROJECT, git_commit, provenance

ROOT = Path(__file__).resolve().parents[1]


def test_the_project_root_is_the_checkout_the_code_runs_from():
    assert PROJECT == ROOT and (PROJECT / "pyproject.toml").is_file()


@pytest.mark.skipif(shutil.which("git") is None or not (ROOT / ".git").exists(),
                    reason="needs git and a git checkout")
def test_provenance_names_the_checkouts_commit():
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True,
                          text=True, check=True).stdout.strip()
    assert git_commit()["commit"] == head
    made = provenance(library=None, wall_s=1.0, processes=1, argv=["evaluate"])
    assert made["git"]["commit"] == head
