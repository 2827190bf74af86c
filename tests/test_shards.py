"""Results that do not depend on how the experiment's work is cut, and a killed run that resumes."""

import dataclasses
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from detection.experiment import (
    MEASURES,
    ExperimentConfig,
    detector_parts,
    merge_runs,
    merge_shards,
    play_runs,
    play_shard,
    run_experiment,
    shard_plan,
)
from detection.rollouts import encoded_means, play_episodes, reconstructions
from detection.shards import (
    SPLIT_DETECTORS_BELOW,
    Shard,
    ShardStore,
    auto_plan,
    auto_shard_runs,
    digest,
    library_fingerprint,
    plan,
)
from learning.library import load_library
from learning.networks import MIN_ROWS, pad_rows
from sim.vector import VectorPredatorPrey

ROOT = Path(__file__).resolve().parents[1]
QUICK = dict(runs=4, episodes=3, intervals=(2,), seed=77)
"""Four runs of three episodes at interval 2: a switch inside every run."""
CLI_DETECTORS = ("bayes-lab-sync", "deep-bpr-plus", "oracle")
"""What `_evaluate` plays."""


@pytest.fixture(scope="module")
def shipped():
    return load_library(ROOT / "learning" / "default_library")


@pytest.fixture(scope="module")
def uninterrupted(shipped) -> str:
    """The results.json of `_evaluate`'s run, played in this process in one piece."""
    config = ExperimentConfig(**QUICK, detectors=CLI_DETECTORS)
    return run_experiment(shipped, config, progress=False, shard_runs=4).to_json()


def _episodes(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    obs = rng.uniform(-1.5, 1.5, (20, n, 14)).astype(np.float32)
    return obs, rng.integers(0, 5, (20, n))


def test_pad_rows_appends_zero_rows_up_to_the_minimum_and_leaves_wider_batches_alone():
    x = torch.ones(2, 3)
    padded = pad_rows(x)
    assert padded.shape == (MIN_ROWS, 3)
    assert torch.equal(padded[:2], x) and not padded[2:].any()
    wide = torch.ones(MIN_ROWS + 1, 3)
    assert pad_rows(wide) is wide
    assert pad_rows(torch.ones(1, 2, 3), 1).shape == (1, MIN_ROWS, 3)
    ten = pad_rows(torch.ones(10, 3), multiple=4)  # and to a multiple, for one-output layers
    assert ten.shape == (12, 3) and (ten[10:] == 0).all() and (ten[:10] == 1).all()
    assert pad_rows(torch.ones(3, 3), multiple=4).shape == (MIN_ROWS, 3)


def _action_logits(model, obs, actions):
    """The decoded action logits of `detection.rollouts.reconstruct_actions`."""
    z = encoded_means(model, obs, actions)
    return model.decode_actions(pad_rows(z, 1))[:, :z.shape[1]]


@torch.no_grad()
def test_a_world_alone_gets_the_same_bits_as_in_a_wide_batch(shipped, rng):
    """Without the padding, PyTorch rounds the rows of a batch of 1 to 3 otherwise (this test
    fails with MIN_ROWS = 1)."""
    model = shipped["vertical"].model
    obs, actions = _episodes(rng, 6)
    wide = _action_logits(model, obs, actions)
    for n in (1, 2, 3):
        alone = _action_logits(model, obs[:, :n], actions[:, :n])
        assert alone.numpy().tobytes() == wide[:, :n].contiguous().numpy().tobytes()
    one, six = shipped["clockwise"].agent(), shipped["clockwise"].agent()
    one.reset(1)
    six.reset(6)
    for t in range(len(obs)):
        assert one.act(obs[t, :1]) == six.act(obs[t])[:1]
        assert one._state.numpy().tobytes() == six._state[:, :1].contiguous().numpy().tobytes()


def test_blocks_of_runs_played_apart_give_the_arrays_of_all_runs_at_once(shipped):
    """Every detector and reference, the step-level ones included; a switch every episode."""
    config = ExperimentConfig(**{**QUICK, "episodes": 2, "intervals": (1,)})
    whole = play_runs(shipped, config, 1, range(config.runs), progress=False)
    assert set(whole) == set(MEASURES)
    assert whole["rewards"].shape == (len(config.detectors), config.runs, config.episodes)
    for size in (1, 3):
        parts = [play_runs(shipped, config, 1, range(a, min(a + size, config.runs)),
                           progress=False) for a in range(0, config.runs, size)]
        merged = merge_runs(parts)
        for m in MEASURES:
            assert merged[m].tobytes() == whole[m].tobytes(), (size, m)


def test_a_block_cut_into_detector_parts_gives_the_arrays_of_all_detectors_at_once(shipped):
    """The parts played apart, each in two blocks of runs, put together in the config's
    detector order: every detector's bits, step-level ones on either side of the cut."""
    detectors = ("bayes-okr", "ideal-observer", "bpr-plus", "bayes-lab-sync-step", "oracle")
    config = ExperimentConfig(**{**QUICK, "episodes": 2, "intervals": (1,)}, detectors=detectors)
    whole = play_runs(shipped, config, 1, range(config.runs), progress=False)
    parts = detector_parts(detectors)
    assert parts == [("ideal-observer", "bayes-lab-sync-step"),
                     ("bayes-okr", "bpr-plus", "oracle")]
    shards = plan([("1", 1)], config.runs, 2, parts)
    assert [(s.part, s.start) for s in shards] == [(0, 0), (0, 2), (1, 0), (1, 2)]
    played = [(s, play_shard(shipped, config, s, progress=False)) for s in reversed(shards)]
    merged = merge_shards(played, detectors)
    for m in MEASURES:
        assert merged[m].tobytes() == whole[m].tobytes(), m


def test_auto_plan_cuts_the_detectors_only_where_the_runs_alone_would_make_small_shards():
    two = [("a",), ("b",)]
    assert auto_plan(40, blocks=1, workers=2, parts=two) == (40, two)  # not 2 x 20 runs
    assert auto_plan(40, blocks=1, workers=4, parts=two) == (20, two)  # 4 shards
    assert auto_plan(40, blocks=2, workers=2, parts=two) == (40, [()])  # a block a worker
    assert auto_plan(40, blocks=1, workers=1, parts=two) == (40, [()])
    assert auto_plan(40, blocks=1, workers=2, parts=[()]) == (20, [()])  # nothing to cut
    big = 2 * SPLIT_DETECTORS_BELOW
    assert auto_plan(big, blocks=1, workers=2, parts=two) == (big // 2, [()])
    config = ExperimentConfig(runs=40, intervals=(10,))
    assert shard_plan(config, 2) == (40, detector_parts(config.detectors))
    assert shard_plan(config, 2, 5) == (5, [()])
    assert shard_plan(config, 2, recording=True) == (40, [()])
    assert Shard("10", 10, 0, 40, 1, ("a",)).file_name == "block-10-runs-000000-000040-part-1.npz"


def test_shards_of_one_run_in_two_processes_give_the_results_of_one_block(shipped):
    config = ExperimentConfig(**QUICK, detectors=("bayes-lab-sync-step", "bpr-plus"))
    one = run_experiment(shipped, config, progress=False, shard_runs=4)
    assert run_experiment(shipped, config, progress=False, shard_runs=1, workers=2) == one


def test_plan_cuts_every_block_into_shards_of_the_given_runs():
    shards = plan([("4", 4), ("10", 10)], runs=5, shard_runs=2)
    assert [(s.key, s.start, s.stop) for s in shards] == [
        ("4", 0, 2), ("4", 2, 4), ("4", 4, 5), ("10", 0, 2), ("10", 2, 4), ("10", 4, 5)]
    assert shards[2].runs == range(4, 5)
    with pytest.raises(ValueError, match="at least 1"):
        plan([("4", 4)], runs=5, shard_runs=0)


def test_auto_shard_runs_gives_every_worker_as_many_shards_of_at_most_the_most_runs():
    assert auto_shard_runs(500, blocks=1, workers=2) == 250  # 2 shards, 1 a worker
    assert auto_shard_runs(500, blocks=4, workers=2) == 500  # one shard an interval
    assert auto_shard_runs(10, blocks=3, workers=2) == 5  # 6 shards, 3 a worker
    assert auto_shard_runs(100, blocks=4, workers=2, most=30) == 25  # k = 4: 16 shards
    assert auto_shard_runs(500, blocks=1, workers=3, most=100) == 84  # k = 6: 3 a worker
    assert auto_shard_runs(3, blocks=1, workers=8) == 1  # more workers than runs


def test_a_store_gives_back_its_own_shards_only(tmp_path, shipped):
    config = ExperimentConfig(**QUICK)
    lines: list[str] = []
    mine = ShardStore(tmp_path, digest(shipped, config), say=lines.append)
    shard = Shard("2", 2, 0, 2)
    measures = {"rewards": np.arange(6.0).reshape(1, 2, 3),
                "detected_steps": np.ones((1, 2, 3, 4), dtype=np.int8)}
    assert mine.load(shard) is None and not lines  # nothing there yet: nothing to say
    path = mine.save(shard, measures)
    loaded = mine.load(shard)
    assert loaded is not None and mine.reused == 1
    for k, v in measures.items():
        assert loaded[k].dtype == v.dtype and loaded[k].tobytes() == v.tobytes()
    assert [p.name for p in tmp_path.iterdir()] == [path.name]  # no temporary file left
    part = Shard("2", 2, 0, 2, 1, ("bpr-plus",))  # a part of the detectors: a file of its own
    assert mine.load(part) is None
    mine.save(part, measures)
    assert mine.load(part) is not None and mine.reused == 2
    mine.check()  # the folder holds this run's shards only
    (tmp_path / part.file_name).unlink()

    other = ExperimentConfig(**{**QUICK, "seed": 78})
    assert ShardStore(tmp_path, digest(shipped, other), say=lines.append).load(shard) is None
    assert len(lines) == 1 and "belongs to another config, library or code" in lines[0]
    assert ShardStore(tmp_path, mine.digest, fresh=True, say=lines.append).load(shard) is None
    path.write_bytes(b"not a shard")
    assert mine.load(shard) is None and "not a readable shard" in lines[-1]


def test_the_digest_follows_the_config_and_the_librarys_content(shipped, untrained_library):
    config = ExperimentConfig(**QUICK)
    assert digest(shipped, config) == digest(shipped, ExperimentConfig(**QUICK))
    assert digest(shipped, config) != digest(shipped, ExperimentConfig(**{**QUICK, "runs": 5}))
    assert library_fingerprint(shipped) != library_fingerprint(untrained_library[0])


def _evaluate(out: Path, *extra: str) -> subprocess.Popen:
    command = [sys.executable, "-m", "bayeslab", "evaluate", "--runs", "4", "--episodes", "3",
               "--intervals", "2", "--seed", "77", "--detectors", *CLI_DETECTORS,
               "--shard-runs", "1", "--workers", "1", "--quiet",
               "--out", str(out), *extra]
    return subprocess.Popen(command, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env={**os.environ, "PYTHONPATH": str(ROOT)})


def test_a_run_killed_with_sigkill_resumes_from_its_finished_shards(tmp_path, uninterrupted):
    out = tmp_path / "out"
    shards = out / "shards"
    killed = _evaluate(out)
    deadline = time.monotonic() + 120
    while not (shards.is_dir() and len(list(shards.glob("*.npz"))) >= 2):
        assert killed.poll() is None, killed.communicate()
        assert time.monotonic() < deadline
        time.sleep(0.05)
    killed.send_signal(signal.SIGKILL)
    killed.wait()
    left = sorted(p.name for p in shards.glob("*.npz"))
    assert 2 <= len(left) < 4 and not (out / "results.json").exists()

    resumed = _evaluate(out)
    stdout, stderr = resumed.communicate(timeout=300)
    assert resumed.returncode == 0, stderr
    assert f"resumed: {len(left)} finished shard(s) reused" in stdout
    assert not shards.exists()  # a whole run leaves nothing to resume
    assert (out / "results.json").read_text() == uninterrupted


def test_a_shard_of_another_config_is_refused_and_fresh_discards_it(
        tmp_path, shipped, uninterrupted):
    other = ExperimentConfig(**{**QUICK, "seed": 78}, detectors=CLI_DETECTORS)
    mine = ExperimentConfig(**QUICK, detectors=CLI_DETECTORS)
    shard = Shard("2", 2, 0, 1)
    measures = play_runs(shipped, other, 2, shard.runs, progress=False)
    stale = ShardStore(tmp_path / "stale" / "shards", digest(shipped, other))
    kept = stale.save(shard, measures).read_bytes()
    run = _evaluate(tmp_path / "stale")
    stdout, stderr = run.communicate(timeout=300)
    assert run.returncode == 2 and not stdout
    assert len(stderr.splitlines()) == 1 and "another config, library or code" in stderr
    assert "--fresh" in stderr
    assert [p.name for p in stale.folder.iterdir()] == [shard.file_name]
    assert (stale.folder / shard.file_name).read_bytes() == kept
    run = _evaluate(tmp_path / "stale", "--fresh")
    stdout, stderr = run.communicate(timeout=300)
    assert run.returncode == 0, stderr
    assert "resumed" not in stdout and not stale.folder.exists()
    assert (tmp_path / "stale" / "results.json").read_text() == uninterrupted
    # Another run's numbers under this run's digest: reused without --fresh, ignored with it.
    ShardStore(tmp_path / "fresh" / "shards", digest(shipped, mine)).save(shard, measures)
    run = _evaluate(tmp_path / "fresh", "--fresh")
    stdout, stderr = run.communicate(timeout=300)
    assert run.returncode == 0, stderr
    assert "resumed" not in stdout and "computed again" not in stderr
    assert (tmp_path / "fresh" / "results.json").read_text() == uninterrupted


def test_the_means_kept_in_play_are_the_encoders_bits_and_spare_it_nothing_else(shipped, rng):
    """The reconstructions decode the means the agents read while playing: the same bits as
    the encoder run over each episode afterwards, so the same reconstructions."""
    names = list(shipped.names)
    agents = [shipped[name].agent() for name in names]
    n = 13
    policies = rng.integers(0, len(agents), n)
    vec = VectorPredatorPrey(n, opponent=names[1], config=shipped.world)
    played = play_episodes(vec, agents, policies, list(range(n)), [names[1]] * n)
    assert (played.means_of == policies).all()
    for j, agent in enumerate(agents):
        rows = np.flatnonzero(policies == j)
        if len(rows):
            encoded = encoded_means(agent.model, played.obs[:-1, rows], played.actions[:, rows])
            assert played.means[:, rows].tobytes() == encoded.contiguous().numpy().tobytes()
    without = dataclasses.replace(played, means=None, means_of=None)
    every = rng.random(n) < 0.5
    for kept, encoded in zip(reconstructions(agents, played, policies, every),
                             reconstructions(agents, without, policies, every), strict=True):
        assert kept.tobytes() == encoded.tobytes()
