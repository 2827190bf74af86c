"""The `bayeslab` command's handling of bad arguments and of the folders it writes."""

from __future__ import annotations

import shutil

import pytest

import bayeslab
import learning.library
from learning.library import DEFAULT_LIBRARY, load_library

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

    assert bayeslab.main([*argv, "--library", str(shipped)]) == 0
    assert "stored in the library" in capsys.readouterr().out
    assert load_library(shipped).extras["offline"]["config"] == {"episodes": 2, "seed": 9}
