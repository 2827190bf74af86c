"""Every example runs, on tiny settings, as a user would run it."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"


def _run(*argv: str, cwd: Path) -> str:
    done = subprocess.run([sys.executable, *argv], cwd=cwd, capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == 0, done.stderr
    return done.stdout


def test_the_quickstart_plays_every_detector(tmp_path):
    out = _run(str(EXAMPLES / "quickstart.py"), "--runs", "1", "--episodes", "2", cwd=tmp_path)
    assert "bayes-lab-sync-step" in out and "oracle" in out


def test_the_custom_detector_plays_beside_the_papers(tmp_path):
    out = _run("-m", "bayeslab", "evaluate", "--plugin", str(EXAMPLES / "custom_detector.py"),
               "--detectors", "forgetful-omega", "bayes-lab-a", "--runs", "1", "--episodes",
               "2", "--intervals", "2", "--workers", "1", "--out", "out", cwd=tmp_path)
    assert "| forgetful-omega |" in out and (tmp_path / "out" / "results.json").is_file()


def test_the_opponent_examples_play_in_the_demo(tmp_path):
    out = _run("-m", "bayeslab", "demo", "--episodes", "1",
               "--opponent-plugin", str(EXAMPLES / "chaser.py"),
               "--opponent-plugin", str(EXAMPLES / "ambush.py"), cwd=tmp_path)
    assert "chaser" in out and "ambush" in out


def test_the_custom_step_detector_plays_step_by_step(tmp_path):
    out = _run("-m", "bayeslab", "evaluate", "--plugin",
               str(EXAMPLES / "custom_step_detector.py"), "--detectors", "forgetful-moves",
               "--runs", "1", "--episodes", "2", "--intervals", "2", "--workers", "1",
               "--out", "out", cwd=tmp_path)
    assert "| forgetful-moves |" in out
    steps = json.loads((tmp_path / "out" / "results.json").read_text())["steps"]["2"]
    assert steps["forgetful-moves"]["step_detection_accuracy"]["mean"] > 0.0


def test_a_team_trained_on_pettingzoo_plays_as_an_opponent(tmp_path):
    pytest.importorskip("pettingzoo")
    example = str(EXAMPLES / "pettingzoo_team.py")
    for folder in ("a", "b"):  # the same file name: torch.save writes the name into the file
        (tmp_path / folder).mkdir()
        out = _run(example, "--episodes", "4", "--seed", "3", "--out", "team.pt",
                   cwd=tmp_path / folder)
        assert "mean predator return" in out
    weights = tmp_path / "a" / "team.pt"
    assert weights.read_bytes() == (tmp_path / "b" / "team.pt").read_bytes()
    _run(example, "--episodes", "4", "--seed", "3", "--out", "team.npz", cwd=tmp_path / "a")
    with np.load(tmp_path / "a" / "team.npz") as arrays:
        assert sorted(arrays.files) == ["b0", "b1", "b2", "w0", "w1", "w2"]
        assert arrays["w0"].shape == (64, 14) and arrays["w2"].shape == (5, 64)
    with pytest.MonkeyPatch.context() as env:  # the demo's process inherits the variable
        env.setenv("BAYESLAB_TEAM_WEIGHTS", str(weights))
        out = _run("-m", "bayeslab", "demo", "--episodes", "1", "--opponent-plugin", example,
                   cwd=tmp_path)
    assert "pettingzoo-team" in out
