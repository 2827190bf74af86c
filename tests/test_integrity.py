"""What never happens to a user's work: repeated blocks, mixed resumes, folders another command
owns, and results a detector could game."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import bayeslab
from detection.detectors import Detector, StepDetector, register
from detection.experiment import ExperimentConfig, run_experiment
from detection.shards import PLAYING_PACKAGES, Shard, ShardStore, digest, tree_fingerprint
from learning import extend
from learning.config import TrainConfig
from learning.infra.files import folder_lock
from learning.train import Trainer
from sim.plugins import load_plugins

ROOT = Path(__file__).resolve().parents[1]
AMBUSH = str(ROOT / "examples" / "ambush.py")


def test_a_repeated_interval_is_refused_before_any_work(tmp_path, capsys):
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as exit_info:
        bayeslab.main(["evaluate", "--intervals", "10,4,10", "--runs", "1", "--out", str(out)])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "interval 10 is given twice" in err[0]
    assert not out.exists()
    with pytest.raises(ValueError, match="interval 4 is given twice"):
        ExperimentConfig(intervals=(4, 4))


def _always_flagging(base: type) -> type:
    """A detector that answers "none of these" always, its belief on type 0."""
    def belief(self) -> np.ndarray:
        return np.eye(self.n_types)[0]

    body = {"name": f"always-none-{base.__name__.lower()}", "reset": lambda self: None,
            "choose": lambda self: 0, "update": lambda self, signals: None,
            "belief": belief, "novel": lambda self: True}
    if base is StepDetector:
        body |= {"choose_step": lambda self: 0, "update_step": lambda self, signals: None}
    return register(type(f"AlwaysNone{base.__name__}", (base,), body))


@pytest.mark.usefixtures("forget_plugins")
def test_a_flag_on_a_library_type_is_a_wrong_detection(untrained_library):
    """Against type 0 and a novel opponent, half and half, a detector whose belief is on type
    0 and that always flags "none of these" is right on the novel half only: by episode and
    by step, in either form, and its false alarms are reported beside."""
    lib, _ = untrained_library
    load_plugins([AMBUSH])
    names = [_always_flagging(base).name for base in (Detector, StepDetector)]
    config = ExperimentConfig(runs=2, intervals=(2,), episodes=8, seed=3, novel=("ambush",),
                              order=(lib.names[0], "ambush"), detectors=(*names, "oracle"))
    result = run_experiment(lib, config, progress=False)
    for name in names:
        episodes, steps = result.results["2"][name], result.steps["2"][name]
        assert episodes["detection_accuracy"]["mean"] == 0.5, name
        assert steps["step_detection_accuracy"]["mean"] == 0.5, name
        assert episodes["novelty"]["false_alarm_rate"] == 1.0, name
    assert result.results["2"]["oracle"]["detection_accuracy"]["mean"] == 1.0
    assert result.steps["2"]["oracle"]["step_detection_accuracy"]["mean"] == 1.0


def _checkpoint(path: Path, config: TrainConfig) -> None:
    """The checkpoint a run of `config` leaves when it is killed after its first batch."""
    Trainer(config, progress=False, checkpoint=path).run(max_batches=1)


def test_a_training_resume_with_other_steps_is_refused_before_any_work(tmp_path, capsys):
    """The learning-rate schedule depends on the steps, and the manifest names them: a
    checkpoint of a run of 12800 steps resumed with --steps 6400 would be mislabelled."""
    out = tmp_path / "lib"
    checkpoint = tmp_path / "lib.checkpoints" / "vertical.pt"
    _checkpoint(checkpoint, TrainConfig(opponent="vertical", seed=0, total_timesteps=12800))
    kept = checkpoint.read_bytes()
    argv = ["train", "--out", str(out), "--steps", "6400", "--workers", "1",
            "--opponents", "vertical", "clockwise"]
    assert bayeslab.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "belongs to a run of 12800 steps, not 6400" in err[0], err
    assert not out.exists() and checkpoint.read_bytes() == kept
    assert sorted(p.name for p in checkpoint.parent.iterdir()) == ["vertical.pt"]
    with pytest.raises(ValueError, match="belongs to a run of 12800 steps"):
        Trainer(TrainConfig(opponent="vertical", seed=0, total_timesteps=6400),
                progress=False, checkpoint=checkpoint)


@pytest.mark.usefixtures("forget_plugins")
def test_an_extend_resume_with_other_steps_is_refused_before_any_work(untrained_library,
                                                                      tmp_path, monkeypatch):
    lib, _ = untrained_library
    load_plugins([AMBUSH])
    base = replace(lib.pairs[lib.names[0]].config, opponent="ambush")
    _checkpoint(tmp_path / "ambush.warm.pt", replace(base, total_timesteps=12800))
    monkeypatch.setattr(extend, "warm_start_scores", _never)
    with pytest.raises(ValueError, match="belongs to a run of 12800 steps, not 6400"):
        extend.extend_library(lib, extend.ExtendConfig(opponent="ambush", total_timesteps=6400),
                              checkpoint_dir=tmp_path)


def _never(*args, **kwargs):
    raise AssertionError("work began before the checks")


@pytest.mark.usefixtures("forget_plugins")
def test_the_shard_digest_covers_the_code_that_plays_a_shard(tmp_path, untrained_library):
    """An edit to the project's own modules, or to a plugin's file, after a killed run makes
    its shards stale: they are played again, never merged with the new code's."""
    for package in PLAYING_PACKAGES:
        shutil.copytree(ROOT / package, tmp_path / "tree" / package,
                        ignore=shutil.ignore_patterns("__pycache__", "*.so"))
    before = tree_fingerprint(tmp_path / "tree")
    (tmp_path / "tree" / "sim" / "physics.py").write_text("# edited\n", encoding="utf-8")
    tree_fingerprint.cache_clear()
    edited = tree_fingerprint(tmp_path / "tree")
    assert edited != before
    team = next((tmp_path / "tree" / "sim" / "pool_teams").glob("*.npz"))  # a trained team
    data = bytearray(team.read_bytes())
    data[len(data) // 2] ^= 0xFF
    team.write_bytes(bytes(data))
    tree_fingerprint.cache_clear()
    assert tree_fingerprint(tmp_path / "tree") != edited

    plugin = tmp_path / "mine.py"
    plugin.write_text((ROOT / "examples" / "custom_detector.py").read_text())
    lib, _ = untrained_library
    config = ExperimentConfig(runs=1, intervals=(2,), episodes=1, plugins=(str(plugin),),
                              detectors=("bayes-lab",))
    shard, lines = Shard("2", 2, 0, 1), []
    ShardStore(tmp_path / "shards", digest(lib, config)).save(shard, {"rewards": np.zeros(1)})
    assert ShardStore(tmp_path / "shards", digest(lib, config)).load(shard) is not None
    plugin.write_text(plugin.read_text() + "\n# edited\n")
    stale = ShardStore(tmp_path / "shards", digest(lib, config), say=lines.append)
    assert stale.load(shard) is None
    assert len(lines) == 1 and "another config, library or code: computed again" in lines[0]


def _one_line(capsys, *words: str) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and all(w in err[0] for w in words), err
    return err[0]


_HOLD = ("import sys, time\nfrom learning.infra.files import folder_lock\n"
         "with folder_lock(sys.argv[1]):\n    print('held', flush=True)\n    time.sleep(120)\n")


def test_a_folder_in_use_is_refused_and_a_dead_holders_lock_is_taken(tmp_path, capsys,
                                                                     untrained_library):
    out = tmp_path / "out"
    holder = subprocess.Popen([sys.executable, "-c", _HOLD, str(out)], cwd=ROOT,
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        _, library = untrained_library
        for argv in (["evaluate", "--runs", "1", "--intervals", "1", "--library", str(library)],
                     ["offline", "--library", str(library)],
                     ["train", "--steps", "1", "--workers", "1"]):
            assert bayeslab.main([*argv, "--out", str(out)]) == 2, argv
            _one_line(capsys, "in use by another bayeslab command", f"pid {holder.pid}")
        assert not out.exists() and not Path(f"{out}.checkpoints").exists()
    finally:
        holder.kill()
        holder.wait()
    lock = tmp_path / ".out.lock"
    assert lock.read_text().strip() == str(holder.pid)  # left by a killed holder
    with folder_lock(out) as held:
        assert held == out and lock.read_text().strip() == str(os.getpid())
    assert not lock.exists()


def test_evaluate_refuses_a_shards_folder_it_did_not_make(tmp_path, capsys, untrained_library):
    _, library = untrained_library
    notes = tmp_path / "out" / "shards" / "notes.txt"
    notes.parent.mkdir(parents=True)
    notes.write_text("keep")
    argv = ["evaluate", "--runs", "1", "--intervals", "1", "--episodes", "1",
            "--detectors", "oracle", "--library", str(library), "--out", str(tmp_path / "out")]
    assert bayeslab.main(argv) == 2
    _one_line(capsys, "notes.txt", "not a shard")
    assert notes.read_text() == "keep"
    notes.unlink()
    assert bayeslab.main(argv) == 0  # a folder of its own shards only is removed once whole
    assert not notes.parent.exists() and (tmp_path / "out" / "results.json").is_file()


def test_overwrite_replaces_only_the_same_commands_outputs(tmp_path, capsys, untrained_library):
    _, library = untrained_library
    out = tmp_path / "out"
    out.mkdir()
    made = {"provenance.json": json.dumps({"command": "bayeslab offline --out out"}),
            "figure4.png": "offline's", "offline.json": "{}"}
    for name, text in made.items():
        (out / name).write_text(text)
    argv = ["evaluate", "--runs", "1", "--intervals", "1", "--detectors", "oracle",
            "--library", str(library), "--out", str(out), "--overwrite"]
    assert bayeslab.main(argv) == 2
    _one_line(capsys, "`bayeslab offline`", "--overwrite replaces only")
    (out / "provenance.json").unlink()
    assert bayeslab.main(argv) == 2
    _one_line(capsys, "no provenance.json names")
    assert {p.name: p.read_text() for p in out.iterdir()} == {
        k: v for k, v in made.items() if k != "provenance.json"}


def test_train_keeps_the_checkpoints_of_opponents_it_did_not_train(tmp_path, capsys):
    out = tmp_path / "lib"
    other = tmp_path / "lib.checkpoints" / "ambush.pt"
    other.parent.mkdir()
    other.write_bytes(b"another run's")
    argv = ["train", "--out", str(out), "--steps", "1", "--workers", "1",
            "--opponents", "vertical", "clockwise"]
    assert bayeslab.main(argv) == 0
    assert [p.name for p in other.parent.iterdir()] == ["ambush.pt"]
    assert other.read_bytes() == b"another run's"
    capsys.readouterr()
    assert bayeslab.main(argv) == 2  # a library is there now
    _one_line(capsys, "holds a policy library", "--overwrite")
    assert bayeslab.main([*argv, "--overwrite"]) == 0


@pytest.mark.usefixtures("forget_plugins")
def test_extend_refuses_to_replace_a_library_without_overwrite(tmp_path, capsys,
                                                               untrained_library):
    _, library = untrained_library
    out = shutil.copytree(library, tmp_path / "bigger")
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    argv = ["extend", "--library", str(library), "--opponent", "ambush", "--opponent-plugin",
            AMBUSH, "--steps", "1", "--warm-episodes", "2", "--episodes", "1", "--workers", "1",
            "--out", str(out), "--report", str(tmp_path / "report")]
    assert bayeslab.main(argv) == 2
    _one_line(capsys, "holds a policy library", "--overwrite")
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert bayeslab.main([*argv[:-1], str(out)]) == 2
    _one_line(capsys, "--report and --out must be two folders")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bigger"]


def test_a_library_folder_is_flushed_file_by_file(tmp_path, monkeypatch, untrained_library):
    synced = []
    real = os.fsync

    def fsync(fd: int) -> None:
        synced.append(Path(os.readlink(f"/proc/self/fd/{fd}")).name)
        real(fd)

    monkeypatch.setattr(os, "fsync", fsync)
    lib, _ = untrained_library
    saved = lib.save(tmp_path / "lib")
    files = sorted(p.name for p in Path(saved).iterdir())
    assert files and set(files) <= set(synced)


@pytest.mark.parametrize("out", [".", "..", "/"])
def test_train_into_the_current_folder_or_the_root_is_one_line(out, tmp_path, monkeypatch,
                                                               capsys):
    here = tmp_path / "here"  # empty: a library could be saved into it, replacing it
    here.mkdir()
    monkeypatch.chdir(here)
    assert bayeslab.main(["train", "--out", out, "--steps", "1", "--workers", "1"]) == 2
    _one_line(capsys, "folder")
    assert [p.name for p in tmp_path.iterdir()] == ["here"] and not any(here.iterdir())


def test_train_record_with_ray_is_refused_before_any_folder_is_made(tmp_path, monkeypatch,
                                                                    capsys):
    monkeypatch.chdir(tmp_path)
    assert bayeslab.main(["train", "--out", "lib", "--record", "x.rrd", "--ray"]) == 2
    _one_line(capsys, "--record needs one process")
    assert list(tmp_path.iterdir()) == []
