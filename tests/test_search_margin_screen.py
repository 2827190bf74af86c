"""The search margin screen (`research/search_margin_screen.py`): every row plays."""

import math

from tests.screens import run_screen


def test_every_row_of_the_search_margin_screen_plays(monkeypatch, capsys, forget_plugins):
    run_screen("search_margin_screen", ["--runs", "1", "--episodes", "2", "--switch-every", "2",
                                        "--search", "1,1", "--margins", "0", "1",
                                        "--workers", "1"], monkeypatch)
    rows = [r.strip("| ").split(" | ") for r in capsys.readouterr().out.splitlines()[2:]]
    assert [r[:2] for r in rows] == [["4:0", "off"], ["4:0", "margin 0"], ["4:0", "margin 1"],
                                     ["0:3", "off"], ["0:3", "margin 0"], ["0:3", "margin 1"]]
    assert all(math.isfinite(float(r[2])) for r in rows)
