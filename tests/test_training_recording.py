"""`bayeslab train --record`: a sample of training episodes, read back exactly."""

import numpy as np
import pytest

from learning.config import TrainConfig
from learning.train import Observer, StepRecord, train
from viz.replay import read_episodes
from viz.training_recording import TrainingRecorder


class _Keep(Observer):
    def __init__(self) -> None:
        self.steps: list[StepRecord] = []

    def on_step(self, step: StepRecord) -> None:
        self.steps.append(step)


def test_recorded_training_episodes_equal_the_training_rollouts(tmp_path):
    config = TrainConfig(opponent="vertical", seed=3, num_envs=4, total_timesteps=4 * 100 * 3,
                         rollout_steps=20)
    keep = _Keep()
    recorder = TrainingRecorder(tmp_path / "train.rrd", every=2)
    train(config, observers=[recorder, keep], progress=False)
    path = recorder.close()
    episodes = read_episodes(path, prefix="train/vertical")
    batches = sorted({s.batch for s in keep.steps if s.batch % 2 == 0})
    assert len(episodes) == len(batches) == 2
    for episode, batch in zip(episodes, batches, strict=True):
        rows = [s for s in keep.steps if s.batch == batch]
        assert np.array_equal(episode.rewards, [r.rewards[0] for r in rows])
        assert np.array_equal(episode.positions, np.stack([r.positions[0] for r in rows]))
        assert np.array_equal(episode.prey_actions, [r.actions[0] for r in rows])


def test_bad_sampling_rate_is_refused(tmp_path):
    with pytest.raises(ValueError, match="at least 1"):
        TrainingRecorder(tmp_path / "x.rrd", every=0)


def test_a_training_recording_says_where_it_came_from(tmp_path, capsys):
    import bayeslab
    from viz.replay import summarize

    path = tmp_path / "train.rrd"
    assert bayeslab.main(["train", "--out", str(tmp_path / "lib"), "--steps", "1", "--workers",
                          "1", "--record", str(path), "--record-every", "1"]) == 0
    made = summarize(path)["provenance"]
    assert made["command"].startswith("bayeslab train --out ") and made["processes"] == 1
    assert made["library"] is None and made["wall_s"] >= 0
