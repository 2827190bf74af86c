"""Recording rollouts into .rrd files and reading them back (viz.recording, viz.replay,
viz.policy_recording).

Exactness: the `P/state` entity stores positions and rewards as float64 and must give back the
rollout's values bit for bit. Rerun's visual types store positions as float32 (`Points2D`) and
scalars as float64 (`Scalars`): the agents' drawn positions are compared exactly with the
float32 cast of the rollout's float64 positions, the reward series exactly with the float64
rewards.
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import bayeslab
import viz.replay
from sim import ENV_ID, PredatorPreyEnv
from viz.recording import (
    HIDDEN_PREDATOR_COLOR,
    PREY_COLOR,
    Episode,
    EpisodeBuffer,
    Recorder,
    pack_rgba,
)
from viz.replay import read_component, read_episodes, read_static, replay, summarize

SEED = 11
EPISODES = 2
STEPS = 100


def _rollout(path: Path, prefix: str = "rollout") -> list[dict[str, np.ndarray]]:
    """Record EPISODES seeded episodes of a seeded random prey; return what the rollout saw.

    The reference values are read straight from the env, not through the buffer, so that the
    buffer is under test too.
    """
    env = PredatorPreyEnv(opponent="clockwise")
    rng = np.random.default_rng(SEED)
    buffer = EpisodeBuffer()
    truth = []
    with Recorder(path, prefix=prefix) as recorder:
        for k in range(EPISODES):
            _, info = env.reset(seed=SEED + k)
            buffer.start(env, info, seed=SEED + k)
            positions, rewards, actions = [], [], []
            done = False
            while not done:
                action = int(rng.integers(5))
                _, reward, terminated, truncated, info = env.step(action)
                buffer.add(env, action, reward, info)
                positions.append(env.unwrapped.world.positions())
                rewards.append(reward)
                actions.append(action)
                done = terminated or truncated
            assert recorder.write_episode(buffer) == k
            truth.append({"positions": np.array(positions), "rewards": np.array(rewards),
                          "actions": np.array(actions)})
    return truth


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[dict[str, np.ndarray]]]:
    path = tmp_path_factory.mktemp("rec") / "episodes.rrd"
    return path, _rollout(path)


def test_state_is_bit_exact(recorded: tuple[Path, list[dict[str, np.ndarray]]]) -> None:
    path, truth = recorded
    episodes = read_episodes(path, "rollout")
    assert len(episodes) == EPISODES
    for k, (episode, want) in enumerate(zip(episodes, truth, strict=True)):
        assert episode.positions.dtype == np.float64 and episode.rewards.dtype == np.float64
        assert episode.positions.shape == (STEPS, 6, 2)
        assert np.array_equal(episode.positions, want["positions"])
        assert np.array_equal(episode.rewards, want["rewards"])
        assert np.array_equal(episode.prey_actions, want["actions"])
        assert episode.opponent == "clockwise" and episode.seed == SEED + k
        assert np.array_equal(episode.radii, [0.3] * 4 + [0.5] * 2)


def test_visual_columns_are_exact(recorded: tuple[Path, list[dict[str, np.ndarray]]]) -> None:
    path, truth = recorded
    steps, drawn = read_component(path, "rollout/agents", "Points2D:positions")
    assert np.array_equal(steps, np.arange(EPISODES * STEPS))
    assert drawn.dtype == np.float32  # rerun's Position2D is float32
    agents = np.concatenate([t["positions"][:, :4] for t in truth]).astype(np.float32)
    assert np.array_equal(drawn, agents)
    radii = read_static(path, "rollout/agents", "Points2D:radii")
    assert np.array_equal(radii, np.full(4, 0.3, dtype=np.float32))
    steps, rewards = read_component(path, "rollout/reward", "Scalars:scalars")
    assert rewards.dtype == np.float64
    assert np.array_equal(rewards[:, 0], np.concatenate([t["rewards"] for t in truth]))
    # Predators out of sight are drawn in the dim colour, the others in the predator colour.
    _, colors = read_component(path, "rollout/agents", "Points2D:colors")
    _, vision = read_component(path, "rollout/state", "vision")
    assert np.array_equal(colors[:, 1:] == pack_rgba(HIDDEN_PREDATOR_COLOR), ~vision)
    assert np.all(colors[:, 0] == pack_rgba(PREY_COLOR))


def test_summary_counts(recorded: tuple[Path, list[dict[str, np.ndarray]]]) -> None:
    path, _ = recorded
    summary = summarize(path)
    assert summary["steps"] == EPISODES * STEPS and summary["episodes"] == EPISODES
    assert summary["runs"] == {"/rollout": {"steps": EPISODES * STEPS, "episodes": EPISODES}}
    for leaf in ("arena/walls", "arena/obstacles", "agents", "agents/vision", "reward",
                 "collisions", "actions/prey", "actions/predators", "state", "episode"):
        assert f"/rollout/{leaf}" in summary["entities"]


def test_several_prefixes_share_a_file(tmp_path: Path) -> None:
    episode = Episode(positions=np.zeros((3, 6, 2)), radii=np.array([0.3] * 4 + [0.5] * 2),
                      vision=np.ones((3, 3), bool), prey_actions=np.zeros(3, np.int64),
                      predator_actions=np.zeros((3, 3), np.int64), rewards=np.full(3, 0.1),
                      collisions=np.zeros((3, 3), bool), opponent="vertical")
    path = tmp_path / "shared.rrd"
    with Recorder(path, prefix="bayes-lab/run0/") as recorder:
        recorder.write_episode(episode)
        recorder.write_episode(episode)
        assert recorder.write_episode(episode, prefix="bayes-lab/run1") == 0
    summary = summarize(path)
    assert summary["runs"] == {"/bayes-lab/run0": {"steps": 6, "episodes": 2},
                               "/bayes-lab/run1": {"steps": 3, "episodes": 1}}
    assert [e.seed for e in read_episodes(path, "bayes-lab/run1")] == [None]


def test_a_recording_says_where_it_came_from(tmp_path: Path) -> None:
    path = tmp_path / "made.rrd"
    made = {"command": "bayeslab evaluate --runs 1", "wall_s": 1.5, "git": None}
    with Recorder(path) as recorder:
        recorder.send_provenance(made)
    summary = summarize(path)
    assert summary["provenance"] == made
    assert not any(e.startswith("/__properties") for e in summary["entities"])
    assert "made by `bayeslab evaluate --runs 1`" in viz.replay.format_summary(summary)
    with Recorder(tmp_path / "plain.rrd"):
        pass
    assert summarize(tmp_path / "plain.rrd")["provenance"] is None


def test_failed_recording_leaves_no_file(tmp_path: Path) -> None:
    path = tmp_path / "never.rrd"
    with pytest.raises(RuntimeError), Recorder(path):
        raise RuntimeError("crash mid-run")
    assert list(tmp_path.iterdir()) == []


def _one_line_error(exc_type: type[Exception], path: Path) -> str:
    with pytest.raises(exc_type) as info:
        summarize(path)
    message = str(info.value)
    assert "\n" not in message and str(path) in message
    return message


def test_bad_files_raise_one_line_errors(recorded: tuple[Path, list[dict[str, np.ndarray]]],
                                         tmp_path: Path) -> None:
    path, _ = recorded
    data = path.read_bytes()
    truncated = tmp_path / "truncated.rrd"
    truncated.write_bytes(data[: len(data) // 2])
    _one_line_error(ValueError, truncated)
    junk = tmp_path / "junk.rrd"
    junk.write_text("not a rerun file\n")
    _one_line_error(ValueError, junk)
    _one_line_error(FileNotFoundError, tmp_path / "missing.rrd")
    with pytest.raises(ValueError):
        read_episodes(truncated)


def test_cli_record_and_replay(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                               capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    out = tmp_path / "cli.rrd"
    assert bayeslab.main(["record", "--opponent", "horizontal", "--episodes", "1", "--seed", "3",
                     "--out", str(out)]) == 0
    assert str(out) in capsys.readouterr().out
    summary = replay(out)
    assert summary["episodes"] == 1
    assert summary["provenance"]["command"] == (f"bayeslab record --opponent horizontal "
                                                f"--episodes 1 --seed 3 --out {out}")
    assert summary["provenance"]["library"] is None  # a random prey reads no library
    printed = capsys.readouterr().out
    assert f"rerun {out}" in printed
    assert bayeslab.main(["replay", str(tmp_path / "missing.rrd")]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


def test_replay_spawns_the_viewer_when_a_display_exists(
        recorded: tuple[Path, list[dict[str, np.ndarray]]], monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    path, _ = recorded
    launched: list[list[str]] = []
    monkeypatch.setenv("DISPLAY", ":0")
    monkeypatch.setattr(viz.replay.subprocess, "Popen",
                        lambda command, **kwargs: launched.append(command))
    replay(path)
    assert len(launched) == 1 and launched[0][-1] == str(path)
    assert "rerun" in Path(launched[0][0]).name or launched[0][1:3] == ["-m", "rerun"]
    assert "viewer" in capsys.readouterr().out


def test_buffer_follows_a_wrapped_env_through_a_snapshot() -> None:
    """A snapshot taken mid-episode changes nothing the buffer reads."""
    env = gym.make(ENV_ID)
    rng = np.random.default_rng(SEED)
    buffer = EpisodeBuffer()
    _, info = env.reset(seed=SEED)
    buffer.start(env, info, seed=SEED)
    positions, done, t = [], False, 0
    while not done:
        if t == 40:
            env.unwrapped.snapshot()
        action = int(rng.integers(5))
        _, reward, terminated, truncated, info = env.step(action)
        buffer.add(env, action, reward, info)
        positions.append(env.unwrapped.world.positions())
        done, t = terminated or truncated, t + 1
    episode = buffer.finish()
    assert episode.steps == STEPS
    assert np.array_equal(episode.positions, np.array(positions))
