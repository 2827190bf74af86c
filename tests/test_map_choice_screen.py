"""The MAP screen (`research/map_choice_screen.py`): every row plays."""

import math

from tests.screens import run_screen


def test_every_row_of_the_map_screen_plays(monkeypatch, capsys, forget_plugins):
    run_screen("map_choice_screen", ["--seeds", "1", "--runs", "1", "--episodes", "3",
                                     "--switch-every", "2", "--step"], monkeypatch)
    rows = capsys.readouterr().out.splitlines()[1:]
    assert [r.split(" | ")[0][2:] for r in rows] == [
        "bayes-lab-sync", "bayes-lab-sync-map", "oracle", "bayes-lab-sync-step",
        "bayes-lab-sync-step-map", "best-single"]
    assert all(math.isfinite(float(v)) for r in rows for v in r.strip("| ").split(" | ")[1:])
