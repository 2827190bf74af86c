"""Training a pair: seeded, bit-identical when repeated or resumed, observed, and the
`train` command."""

from __future__ import annotations

import json
from dataclasses import replace

import pytest
import torch

import bayeslab
from learning.config import TrainConfig
from learning.evaluate import episode_returns, evaluation_seeds, random_prey
from learning.library import load_library
from learning.networks import (
    build_models,
)
from learning.train import Trainer, derive_seed, train, train_library, world_seeds
from sim.config import DEFAULT_CONFIG
from sim.opponents import OPPONENT_NAMES
from tests.tiny import TINY, TINY_MODEL, curve, states_equal


def test_seeds_are_derived_and_distinct():
    assert derive_seed(0, 1, 2) == derive_seed(0, 1, 2)
    assert derive_seed(0, 1, 2) != derive_seed(0, 2, 1)
    a = world_seeds(0, "vertical", 0, 8)
    assert a == world_seeds(0, "vertical", 0, 8)
    assert len(set(a + world_seeds(0, "vertical", 1, 8) + world_seeds(0, "clockwise", 0, 8))) == 24
    assert evaluation_seeds(0, "vertical", 4) != a[:4]


def test_tiny_training_run_is_bit_identical_when_repeated():
    first = Trainer(TINY, progress=False).run()
    second = Trainer(TINY, progress=False).run()
    assert curve(first) == curve(second)
    assert states_equal(first.policy.state_dict(), second.policy.state_dict())
    assert states_equal(first.model.state_dict(), second.model.state_dict())
    assert first.updates == 4
    other = Trainer(replace(TINY, seed=4), progress=False).run()
    assert not states_equal(first.policy.state_dict(), other.policy.state_dict())
    # Training must actually move both networks away from their initialisation.
    policy, model = build_models(TINY_MODEL, seed=derive_seed(TINY.seed, 0, 0))
    assert not states_equal(policy.state_dict(), first.policy.state_dict())
    assert not states_equal(model.state_dict(), first.model.state_dict())


def test_resumed_run_matches_uninterrupted_run(tmp_path):
    three = replace(TINY, total_timesteps=4 * 100 * 3)
    whole = Trainer(three, progress=False).run()
    checkpoint = tmp_path / "run.pt"
    Trainer(three, progress=False, checkpoint=checkpoint).run(max_batches=2)  # "interrupted"
    resumed = Trainer(three, progress=False, checkpoint=checkpoint)
    assert resumed.batch == 2
    resumed.run()
    assert curve(resumed) == curve(whole)
    assert states_equal(whole.policy.state_dict(), resumed.policy.state_dict())
    assert states_equal(whole.model.state_dict(), resumed.model.state_dict())
    with pytest.raises(ValueError, match="another training config"):
        Trainer(replace(three, policy_lr=1e-2), progress=False, checkpoint=checkpoint)
    (tmp_path / "bad.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="unreadable"):
        Trainer(three, progress=False, checkpoint=tmp_path / "bad.pt")


def test_observers_and_summary():
    class Count:
        steps = 0
        batches = 0

        def on_step(self, step):
            Count.steps += 1
            assert step.obs.shape == (4, 14) and step.predator_actions.shape == (4, 3)

        def on_batch(self, record):
            Count.batches += 1

    pair = train(TINY, observers=[Count()], progress=False)
    assert (Count.steps, Count.batches) == (200, 2)
    summary = pair.training
    assert summary["batches"] == 2 and summary["timesteps"] == 800
    assert len(summary["curve"]) == 2
    json.dumps(summary)
    with pytest.raises(ValueError, match="rollout_steps"):
        Trainer(replace(TINY, rollout_steps=30))
    with pytest.raises(ValueError, match="unknown opponent"):
        Trainer(replace(TINY, opponent="diagonal"))


def test_train_library_trains_one_pair_per_opponent():
    config = replace(TINY, total_timesteps=400)
    library = train_library(config, opponents=("vertical", "clockwise"), progress=False)
    assert library.names == ["vertical", "clockwise"]
    assert library["clockwise"].config.opponent == "clockwise"
    assert not states_equal(library["vertical"].policy.state_dict(),
                             library["clockwise"].policy.state_dict())
    with pytest.raises(KeyError, match="horizontal"):
        library["horizontal"]
    # Two processes give the same pairs as one.
    parallel = train_library(config, opponents=("vertical", "clockwise"), workers=2,
                             progress=False)
    for name in library.names:
        assert states_equal(parallel[name].state_dict(), library[name].state_dict())
        assert parallel[name].training["curve"] == library[name].training["curve"]



def test_train_command_writes_a_library_with_its_command(tmp_path, capsys):
    out = tmp_path / "lib"
    assert bayeslab.main(["train", "--out", str(out), "--steps", "1", "--workers", "1"]) == 0
    assert f"wrote the library to {out}" in capsys.readouterr().out
    library = load_library(out)
    assert library.names == list(OPPONENT_NAMES)
    assert library.extras["training"]["command"] == f"bayeslab train --out {out} --seed 0 --steps 1"
    assert not out.with_name("lib.checkpoints").exists()



@pytest.mark.expensive
def test_short_training_against_vertical_beats_a_random_prey():
    """A minute of training (800k steps) halves a random prey's shortfall from +10."""
    config = TrainConfig(opponent="vertical", seed=0, total_timesteps=800_000)
    pair = train(config, progress=False)
    trained = episode_returns(pair.agent(), "vertical", episodes=128, seed=1).mean()
    baseline = episode_returns(random_prey(0), "vertical", episodes=128, seed=1).mean()
    perfect = 0.1 * DEFAULT_CONFIG.episode_steps
    assert perfect - trained < 0.5 * (perfect - baseline), (trained, baseline)


def test_a_runs_initial_weights_do_not_depend_on_the_callers_thread_count():
    # Orthogonal initialisation's QR rounds differently on 1 and 2 threads at the default sizes,
    # so a Trainer built in a process on 2 threads once began from other weights than the CLI's.
    config = TrainConfig(opponent="vertical", seed=5, num_envs=2, total_timesteps=200)
    before = torch.get_num_threads()
    states = []
    try:
        for threads in (1, 2):
            torch.set_num_threads(threads)
            trainer = Trainer(config, progress=False)
            assert torch.get_num_threads() == threads  # the caller's count is restored
            states.append([v.clone() for v in [*trainer.policy.state_dict().values(),
                                                *trainer.model.state_dict().values()]])
    finally:
        torch.set_num_threads(before)
    assert all(torch.equal(a, b) for a, b in zip(*states, strict=True))
