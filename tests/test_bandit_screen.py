"""The bandit screen (`research/bandit_screen.py`): every variant plays, and each prints a row."""

import math

from tests.screens import run_screen


def test_every_variant_of_the_bandit_screen_plays_a_row(monkeypatch, capsys, forget_plugins):
    screen = run_screen("bandit_screen", ["--runs", "1", "--episodes", "6", "--switch-every",
                                          "2", "--unseen", "1"], monkeypatch)
    rows = [line for line in capsys.readouterr().out.splitlines() if line.startswith("| bayes")]
    assert [r.split(" | ")[0][2:] for r in rows] == [
        "bayes-lab-sync", *(f"bayes-lab-sync-{tag}" for tag in screen.VARIANTS)]
    for row in rows:  # the unseen and seen columns are '-' where the runs drew no such episode
        assert math.isfinite(float(row.strip("| ").split(" | ")[-1]))
