"""The agent that plays a pair online: its actions, its memory and its baseline."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from detection.references import reference_act
from learning.agent import Agent
from learning.evaluate import episode_returns, random_prey
from learning.networks import (
    ModelConfig,
    build_models,
)
from tests.tiny import TINY_MODEL, awkward_observations, rollout_actions, tiny_pair


def test_agent_act_and_reconstruct_shapes_and_determinism():
    pair = tiny_pair()
    greedy = rollout_actions(pair.agent())
    assert greedy.shape == (30, 3) and greedy.dtype == np.int64
    assert ((greedy >= 0) & (greedy < 5)).all()
    assert np.array_equal(greedy, rollout_actions(pair.agent()))
    sampled = rollout_actions(pair.agent(greedy=False, seed=2))
    assert np.array_equal(sampled, rollout_actions(pair.agent(greedy=False, seed=9)))  # reseed
    agent = pair.agent()
    with pytest.raises(RuntimeError):
        agent.act(np.zeros((2, 14), dtype=np.float32))
    agent.reset(2)
    with pytest.raises(ValueError):
        agent.act(np.zeros((3, 14), dtype=np.float32))

    rng = np.random.default_rng(0)
    obs = rng.uniform(-3, 3, (12, 14)).astype(np.float32)
    actions = rng.integers(0, 5, 12)
    rec = agent.reconstruct(obs, actions)
    assert rec.action_probs.shape == (12, 3, 5)
    assert np.allclose(rec.action_probs.sum(-1), 1.0, atol=1e-5)
    assert rec.actions.shape == (12, 3)
    assert np.array_equal(rec.actions, rec.action_probs.argmax(-1))
    assert rec.observations.shape == (12, 3, 14)
    # Causal: the reconstruction of step t depends only on steps up to t.
    prefix = agent.reconstruct(obs[:5], actions[:5])
    assert np.allclose(prefix.action_probs, rec.action_probs[:5], atol=1e-6)
    with pytest.raises(ValueError):
        agent.reconstruct(obs, actions[:3])


@torch.no_grad()
def _play_both_ways(agents: list[Agent], obs: np.ndarray, act):
    """Actions and GRU states of `agents` on (T, N, 14) observations, as `play_episodes` plays
    them (agent j on the worlds j, j + len(agents), ...)."""
    n = obs.shape[1]
    agents = agents[:n]
    rows = [np.arange(j, n, len(agents)) for j in range(len(agents))]
    for agent, r in zip(agents, rows, strict=True):
        agent.reset(len(r), seed=3)
    taken = np.zeros(obs.shape[:2], dtype=np.int64)
    states = []
    for o in obs:
        for agent, r in zip(agents, rows, strict=True):
            taken[len(states), r] = act(agent, o[r])
        states.append(torch.cat([agent._state for agent in agents], dim=1).clone())
    return taken, torch.stack(states)


@pytest.mark.parametrize("greedy", [True, False])
@pytest.mark.parametrize("config", [TINY_MODEL, ModelConfig()], ids=["tiny", "shipped-size"])
def test_agent_act_is_the_plain_module_step_bit_for_bit(greedy, config):
    agents = [Agent(*build_models(config, seed=s), greedy=greedy, seed=s) for s in range(3)]
    rng = np.random.default_rng(8)
    for n in (1, 4, 7):
        obs = np.stack([awkward_observations(rng, n) for _ in range(12)])
        new = _play_both_ways(agents, obs, Agent.act)
        old = _play_both_ways(agents, obs, reference_act)
        assert np.array_equal(new[0], old[0])
        assert new[1].numpy().tobytes() == old[1].numpy().tobytes()


def test_an_agent_brought_up_to_date_late_acts_and_remembers_as_one_that_read_every_step():
    # `act_in` and `remember` as the step-level player uses them: an agent's memory of a world
    # caught up (one GRU call over the missed steps) only when it is about to act there.
    every, late = (Agent(*build_models(ModelConfig(), seed=1)) for _ in range(2))
    rng = np.random.default_rng(11)
    n, steps = 9, 30
    obs = np.stack([awkward_observations(rng, n) for _ in range(steps)])
    every.reset(n)
    late.reset(n)
    prev = np.full((steps + 1, n), -1)  # prev[t]: the action taken before step t
    read = np.zeros(n, dtype=np.int64)  # the step each world's memory reads next in `late`

    def catch_up(rows: np.ndarray, t: int) -> None:
        for start in np.unique(read[rows]).tolist():
            behind = rows[read[rows] == start]
            if start < t:
                late.remember(behind, obs[start:t, behind], prev[start:t, behind])
        read[rows] = t

    for t in range(steps):
        prev[t + 1] = every.act(obs[t])
        mine = np.flatnonzero(rng.random(n) < 0.3)
        if len(mine):
            catch_up(mine, t)
            acted = late.act_in(mine, obs[t, mine], prev[t, mine])
            assert np.array_equal(acted, prev[t + 1, mine])
            read[mine] = t + 1
    assert read.min() < steps - 1  # some worlds are far behind
    catch_up(np.arange(n), steps)
    assert late._state.numpy().tobytes() == every._state.numpy().tobytes()
    with pytest.raises(ValueError, match="greedy"):
        Agent(*build_models(TINY_MODEL), greedy=False).act_in(mine, obs[0, mine], prev[0, mine])


def test_agent_act_reads_the_observations_anew_when_an_array_is_rewritten():
    agents = [Agent(*build_models(TINY_MODEL, seed=s)) for s in range(2)]
    twins = [Agent(*build_models(TINY_MODEL, seed=s)) for s in range(2)]
    for a in agents + twins:
        a.reset(5)
    obs = awkward_observations(np.random.default_rng(1), 5)
    buffer = obs.copy()
    for t in range(6):  # one array, rewritten in place between the steps
        buffer[:] = np.roll(obs, t, axis=0)
        for agent, twin in zip(agents, twins, strict=True):
            assert np.array_equal(agent.act(buffer), reference_act(twin, buffer.copy()))


def test_random_prey_baseline_is_seeded():
    a = episode_returns(random_prey(1), "clockwise", episodes=3, seed=2, num_envs=3)
    b = episode_returns(random_prey(1), "clockwise", episodes=3, seed=2, num_envs=3)
    assert a.shape == (3,) and np.array_equal(a, b)
