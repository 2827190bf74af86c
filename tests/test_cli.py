"""The `bayeslab` command's handling of bad arguments and of the folders it writes."""

from __future__ import annotations

import csv
import io
import json
import os
import shutil
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import bayeslab
import learning.library
from learning.library import DEFAULT_LIBRARY, load_library

ROOT = Path(__file__).resolve().parents[1]

# Options that keep a command short, so that a check that went missing fails fast.
_QUICK = {"train": ["--out", "lib", "--steps", "1", "--workers", "1"],
          "offline": ["--out", "out"],
          "evaluate": ["--runs", "1", "--intervals", "1", "--detectors", "oracle"],
          "demo": [], "record": []}


@pytest.mark.parametrize(("command", "bad"), [
    ("train", ["--steps", "0"]),
    ("train", ["--workers", "0"]),
    ("train", ["--seed", "-1"]),
    ("train", ["--record", "x.rrd", "--record-every", "0"]),
    ("offline", ["--episodes", "0"]),
    ("evaluate", ["--runs", "-2"]),
    ("evaluate", ["--runs", "ten"]),
    ("evaluate", ["--workers", "0"]),
    ("evaluate", ["--record", "x.rrd", "--record-runs", "0"]),
    ("evaluate", ["--search", "0,3"]),
    ("evaluate", ["--search", "3,0"]),
    ("demo", ["--episodes", "0"]),
    ("record", ["--episodes", "0"]),
    ("record", ["--seed", "-3"]),
])
def test_bad_counts_and_seeds_are_one_line_before_any_work(command, bad, tmp_path, monkeypatch,
                                                           capsys):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exit_info:
        bayeslab.main([command, *_QUICK[command], *bad])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and bad[-2] in err[0]
    assert list(tmp_path.iterdir()) == []


def test_outputs_never_replace_a_file_or_a_foreign_folder(tmp_path, capsys):
    file = tmp_path / "notes.txt"
    file.write_text("keep")
    folder = tmp_path / "work"
    folder.mkdir()
    (folder / "data.csv").write_text("keep")
    quick = ["--steps", "1", "--workers", "1"]  # so that a missed check fails fast
    for argv in (["train", "--out", str(file), *quick], ["train", "--out", str(folder), *quick],
                 ["offline", "--out", str(file)], ["evaluate", "--out", str(file)]):
        assert bayeslab.main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and ("is a file" in err[0] or "no manifest.json" in err[0]), err
    assert file.read_text() == "keep"
    assert [p.name for p in folder.iterdir()] == ["data.csv"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt", "work"]


def test_offline_stores_models_only_in_a_library_it_is_given(tmp_path, monkeypatch, capsys):
    shipped = shutil.copytree(DEFAULT_LIBRARY, tmp_path / "shipped")
    monkeypatch.setattr(learning.library, "DEFAULT_LIBRARY", shipped)
    before = {p.name: p.read_bytes() for p in shipped.iterdir()}
    argv = ["offline", "--episodes", "2", "--seed", "9", "--out", str(tmp_path / "out")]
    assert bayeslab.main(argv) == 0
    assert "left as it is" in capsys.readouterr().out
    assert {p.name: p.read_bytes() for p in shipped.iterdir()} == before
    assert (tmp_path / "out" / "offline.json").is_file()

    assert bayeslab.main([*argv, "--library", str(shipped), "--overwrite"]) == 0
    assert "stored in the library" in capsys.readouterr().out
    assert load_library(shipped).extras["offline"]["config"] == {"episodes": 2, "seed": 9}


def _evaluate(out, *extra):
    return bayeslab.main(["evaluate", "--runs", "3", "--episodes", "4", "--intervals", "2",
                          "--detectors", "oracle", "bpr-plus", "--workers", "1", "--out",
                          str(out), *extra])


def test_evaluate_writes_one_runs_outputs_with_per_run_rows_and_provenance(tmp_path, capsys,
                                                                           monkeypatch):
    old = os.umask(0o022)
    try:
        assert _evaluate(tmp_path / "a") == 0
    finally:
        os.umask(old)
    out = tmp_path / "a"
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted(["results.json", "table1.md", "runs.csv", "provenance.json",
                            "figure8_interval2.png", "figure9_interval2.png",
                            "figure10_interval2.png", "figure11.png", "figure12.png"])
    assert {stat.S_IMODE((out / n).stat().st_mode) for n in names} == {0o644}
    results = json.loads((out / "results.json").read_text())
    rows = list(csv.DictReader(io.StringIO((out / "runs.csv").read_text())))
    assert len(rows) == 2 * 3  # detectors x runs, one block
    for detector in ("oracle", "bpr-plus"):
        mine = [float(r["accumulated_reward"]) for r in rows if r["detector"] == detector]
        assert np.mean(mine) == pytest.approx(
            results["results"]["2"][detector]["accumulated_reward"]["mean"])
    made = json.loads((out / "provenance.json").read_text())
    assert made["command"].startswith("bayeslab evaluate --runs 3")
    assert len(made["library"]["sha256"]) == 64 and made["processes"] == 1
    assert "wall_s" not in json.dumps(results)  # results.json stays a function of the seed
    assert "[" in (out / "table1.md").read_text()  # the 95% confidence intervals

    # Another run into the same folder is refused, then replaces every old output.
    capsys.readouterr()
    assert _evaluate(out) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--overwrite" in err[0]
    (out / "figure8.png").write_bytes(b"an old interval-10 figure")
    (out / "notes.txt").write_text("mine")
    assert bayeslab.main(["evaluate", "--runs", "1", "--episodes", "4", "--intervals", "4",
                          "--detectors", "oracle", "--workers", "1", "--out", str(out),
                          "--overwrite"]) == 0
    assert not (out / "figure8.png").exists() and (out / "notes.txt").read_text() == "mine"
    assert json.loads((out / "results.json").read_text())["config"]["runs"] == 1
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no staging left


def test_a_library_without_offline_models_is_refused_before_any_output(tmp_path, capsys):
    bare = tmp_path / "bare"
    library = load_library(DEFAULT_LIBRARY)
    library.extras.pop("offline")
    library.save(bare)
    for extra in (["--library", str(bare)], ["--record", str(tmp_path / "foo.txt")]):
        assert _evaluate(tmp_path / "out", *extra) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1, err
    assert "bayeslab offline --library" in err[0] or ".rrd" in err[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bare"]  # no empty --out folder


def test_help_shows_defaults_and_a_description_for_users(capsys):
    for command, default in (("evaluate", "(default: 10)"), ("train", "(default: 0)"),
                             ("train", "(default: 8000000"), ("offline", "(default: 100)")):
        with pytest.raises(SystemExit):
            bayeslab.main([command, "--help"])
        text = capsys.readouterr().out
        assert default in text and "(default: None)" not in text, command
    with pytest.raises(SystemExit):
        bayeslab.main(["--help"])
    assert "parses arguments" not in capsys.readouterr().out  # not the developer docstring


def test_progress_bars_stay_out_of_a_log(tmp_path, capsys):
    assert bayeslab.main(["evaluate", "--runs", "1", "--episodes", "2", "--intervals", "2",
                          "--detectors", "oracle", "--out", str(tmp_path / "o")]) == 0
    err = capsys.readouterr().err
    assert "\r" not in err and "\x1b" not in err  # stderr is not a terminal here


_PLUGIN = '''
from detection.detectors import Detector, register


@register
class Broken(Detector):
    name = "broken"

    def reset(self):
        pass

    def choose(self):
        return 0

    def belief(self):
        import numpy as np
        return np.full(self.n_types, 1 / self.n_types)

    def update(self, signals):
        raise ValueError("a bug in my update")
'''


@pytest.mark.usefixtures("forget_plugins")
def test_an_error_inside_a_plugin_shows_its_traceback_and_names_the_plugin(tmp_path, capsys):
    plugin = tmp_path / "broken.py"
    plugin.write_text(_PLUGIN)
    argv = ["evaluate", "--runs", "1", "--episodes", "2", "--intervals", "2", "--plugin",
            str(plugin), "--detectors", "broken", "--out", str(tmp_path / "o")]
    assert bayeslab.main(argv) == 1
    err = capsys.readouterr().err
    assert "Traceback" in err and "in update" in err
    assert err.strip().splitlines()[-1] == (f"bayeslab: error in plugin {str(plugin)!r}: "
                                            "a bug in my update")
    # Bad input keeps its one line, and --debug shows the traceback of that too.
    assert bayeslab.main(["evaluate", "--runs", "1", "--order", "nobody"]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
    assert bayeslab.main(["--debug", "evaluate", "--runs", "1", "--order", "nobody"]) == 1
    assert "Traceback" in capsys.readouterr().err


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_an_interruption_ends_in_one_line_and_stops_the_workers(sig, tmp_path):
    out = tmp_path / "out"
    command = [sys.executable, "-m", "bayeslab", "evaluate", "--runs", "40", "--intervals",
               "4,10", "--workers", "2", "--detectors", "bayes-lab", "--out", str(out)]
    # A shell without job control starts background commands with SIGINT ignored, and Python
    # keeps an ignored SIGINT ignored: the command gets the default, as from a terminal.
    process = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True,
                               preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    _wait_for_children(process.pid, 2)  # the worker processes are starting
    process.send_signal(sig)
    _, err = process.communicate(timeout=120)
    assert process.returncode == 130
    assert err.strip().splitlines() == [
        "bayeslab: interrupted; no output was left half-written (a command writes its outputs "
        "at once, when it ends)"]
    assert not out.exists()


def _wait_for_children(pid: int, count: int, timeout: float = 120.0) -> None:
    """Return once process `pid` has `count` child processes (Linux's /proc): the workers are
    being started, the moment at which a signal once left a half-started one to print a
    traceback."""
    deadline = time.monotonic() + timeout
    children = Path(f"/proc/{pid}/task/{pid}/children")
    while len(children.read_text().split()) < count:
        assert time.monotonic() < deadline, f"no {count} children of {pid}"
        time.sleep(0.01)


@pytest.mark.usefixtures("forget_plugins")
def test_a_plugin_that_registers_a_taken_name_gets_one_line(tmp_path, capsys):
    """A refusal by bayes-lab's own checks, while a plugin loads, is bad input: one line
    naming the plugin, exit 2."""
    plugin = tmp_path / "taken.py"
    plugin.write_text("import bayeslab\n\n\n@bayeslab.register_opponent\nclass Taken:\n"
                      "    name = 'vertical'\n")
    assert bayeslab.main(["demo", "--episodes", "1", "--opponent-plugin", str(plugin)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"bayeslab: error in plugin {str(plugin)!r}: ")
