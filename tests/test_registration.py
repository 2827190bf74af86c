"""The registered env's episodes last as long as its config says, made singly or as a vector."""

import warnings
from dataclasses import replace

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.wrappers import TimeLimit

import sim
from sim.vector import VectorPredatorPrey

LONG = replace(sim.DEFAULT_CONFIG, episode_steps=200)


def _truncation_step(env: gym.Env, limit: int) -> int | None:
    """The step (1-based) at which `env` first truncates, None if not within `limit` steps."""
    env.reset(seed=3)
    actions = np.random.default_rng(3).integers(5, size=limit)
    for t, action in enumerate(actions, start=1):
        _, _, terminated, truncated, _ = env.step(int(action))
        assert not terminated
        if truncated:
            return t
    return None


def _has_time_limit(env: gym.Env) -> bool:
    while isinstance(env, gym.Wrapper):
        if isinstance(env, TimeLimit):
            return True
        env = env.env
    return False


def test_registration_sets_no_episode_limit():
    assert gym.spec(sim.ENV_ID).max_episode_steps is None
    env = gym.make(sim.ENV_ID)
    assert not _has_time_limit(env) and env.spec.max_episode_steps is None


def test_make_truncates_at_the_configs_episode_steps():
    env = gym.make(sim.ENV_ID, config=LONG)
    assert env.unwrapped.config.episode_steps == 200
    assert _truncation_step(env, 250) == 200


def test_make_truncates_at_100_by_default():
    assert _truncation_step(gym.make(sim.ENV_ID), 150) == 100


def test_make_vec_follows_the_configs_episode_steps():
    envs = gym.make_vec(sim.ENV_ID, num_envs=2, config=LONG)
    assert type(envs) is VectorPredatorPrey and envs.config == LONG
    envs.reset(seed=4)
    actions = np.random.default_rng(4).integers(5, size=(200, 2))
    for t, action in enumerate(actions, start=1):
        _, _, terminated, truncated, _ = envs.step(action)
        assert not terminated.any()
        assert truncated.tolist() == [t == 200] * 2


def test_make_vec_still_refuses_a_shorter_explicit_limit():
    with pytest.raises(ValueError, match=r"set WorldConfig\.episode_steps instead of max_episode"):
        gym.make_vec(sim.ENV_ID, num_envs=2, config=LONG, max_episode_steps=150)


@pytest.mark.parametrize("config", [sim.DEFAULT_CONFIG, LONG], ids=["default", "long"])
def test_check_env_passes(config):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(gym.make(sim.ENV_ID, config=config).unwrapped)
