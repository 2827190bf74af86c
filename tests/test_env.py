"""The Gymnasium env: its checks, registration, actions, episodes and vector form."""

import warnings
from dataclasses import replace

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import sim
import sim.physics
from sim.opponents import OPPONENT_NAMES
from sim.vector import VectorPredatorPrey
from tests.conftest import assert_same_rollouts, rollout


def test_check_env_passes_without_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # Made through its spec, so that the checker renders every declared render mode.
        check_env(gym.make(sim.ENV_ID).unwrapped)


def test_make_registers_env_and_opponent_changes_between_episodes():
    env = gym.make(sim.ENV_ID, opponent="vertical")
    _, info = env.reset(seed=0)
    assert info["opponent"] == "vertical"
    _, info = env.reset(options={"opponent": "clockwise"})
    assert info["opponent"] == "clockwise" and env.unwrapped.opponent == "clockwise"
    _, _, _, _, info = env.step(0)
    assert set(info) == {"predator_actions", "collisions", "vision"}
    assert info["predator_actions"].shape == (3,) and info["collisions"].dtype == bool
    world = env.unwrapped.world
    assert world.positions().shape == (6, 2) and world.positions().dtype == np.float64
    assert world.velocities().shape == (6, 2) and world.velocities().dtype == np.float64
    assert world.radii().shape == (6,)


def test_unknown_opponent_is_a_clear_error():
    with pytest.raises(ValueError, match="unknown opponent policy 'diagonal'"):
        sim.PredatorPreyEnv(opponent="diagonal")
    env = sim.PredatorPreyEnv()
    with pytest.raises(ValueError, match="known: vertical"):
        env.reset(seed=0, options={"opponent": "diagonal"})


@pytest.mark.parametrize(("action", "match"), [
    (5, "0..4"), (-1, "0..4"), (1.5, "integers"), (True, "integers"), ([1, 2], "shape"),
])
def test_an_invalid_action_is_a_clear_error_and_changes_nothing(action, match):
    env, fresh = sim.PredatorPreyEnv(), sim.PredatorPreyEnv()
    env.reset(seed=0)
    fresh.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        env.step(action)
    assert env.snapshot().step == 0
    assert np.array_equal(env.step(np.int64(4))[0], fresh.step(4)[0])


def test_vector_step_checks_actions():
    envs = VectorPredatorPrey(2, opponent="vertical")
    envs.reset(seed=[1, 2])
    for actions, match in (([0, 1, 2], "shape"), ([0, 9], "0..4"), ([0.0, 1.0], "integers")):
        with pytest.raises(ValueError, match=match):
            envs.step(np.array(actions))
    with pytest.raises(ValueError, match="shape"):
        envs.step_joint(np.array([0, 1]), np.zeros((2, 2), dtype=np.int64))
    assert envs.batch.t == 0


def test_episode_truncates_after_100_steps(rng):
    env = sim.PredatorPreyEnv()
    env.reset(seed=3)
    steps = rollout(env, rng.integers(5, size=100))
    assert [s[2] for s in steps] == [False] * 99 + [True]


@pytest.mark.parametrize("opponent", OPPONENT_NAMES)
def test_seeded_reset_and_rollout_are_deterministic(opponent, rng):
    actions = rng.integers(5, size=100)
    runs = []
    for _ in range(2):
        env = sim.PredatorPreyEnv(opponent=opponent)
        obs, _ = env.reset(seed=7)
        runs.append((obs, rollout(env, actions)))
    assert runs[0][0].tobytes() == runs[1][0].tobytes()
    assert_same_rollouts(runs[0][1], runs[1][1])
    other = sim.PredatorPreyEnv(opponent=opponent)
    assert other.reset(seed=8)[0].tobytes() != runs[0][0].tobytes()


def test_vector_matches_single_envs(rng):
    opponents = list(OPPONENT_NAMES) * 2
    seeds = list(range(40, 48))
    vec = VectorPredatorPrey(8, opponent=opponents)
    obs, _ = vec.reset(seed=seeds)
    actions = rng.integers(5, size=(100, 8))
    vec_steps = [vec.step(a) for a in actions]
    for i in range(8):
        env = sim.PredatorPreyEnv(opponent=opponents[i])
        assert env.reset(seed=seeds[i])[0].tobytes() == obs[i].tobytes()
        for (o, r, tr, info), (vo, vr, _, vtr, vinfo) in zip(
            rollout(env, actions[:, i]), vec_steps, strict=True
        ):
            assert o.tobytes() == vo[i].tobytes() and r == vr[i] and tr == vtr[i]
            assert np.array_equal(info["predator_actions"], vinfo["predator_actions"][i])
            assert np.array_equal(info["collisions"], vinfo["collisions"][i])


def test_make_vec_builds_the_native_vector():
    config = replace(sim.DEFAULT_CONFIG, episode_steps=20)
    envs = gym.make_vec(sim.ENV_ID, num_envs=3, vectorization_mode="vector_entry_point",
                        opponent="clockwise", config=config)
    assert type(envs) is VectorPredatorPrey and envs.num_envs == 3
    assert envs.opponents == ["clockwise"] * 3 and envs.config == config
    assert envs.spec.id == sim.ENV_ID
    direct = VectorPredatorPrey(3, opponent="clockwise", config=config)
    assert envs.reset(seed=5)[0].tobytes() == direct.reset(seed=5)[0].tobytes()
    # Without a mode, Gymnasium prefers the registered vector entry point.
    assert type(gym.make_vec(sim.ENV_ID, num_envs=2)) is VectorPredatorPrey
    with pytest.raises(ValueError, match=r"set WorldConfig\.episode_steps instead of max_episode"):
        gym.make_vec(sim.ENV_ID, num_envs=2, max_episode_steps=50)
