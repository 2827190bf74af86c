"""The in-context baseline (`learning.in_context`, TAO) on this world: its dataset and its play.

Its dataset is the library's own pairs: `episodes` episodes of response k against seen team k,
for every k, with layouts and draws seeded per team; the response samples as in training and
each step is labelled with its most probable action (`collect_episodes`). It plays a run as TAO
deploys: the context is the run's last C episodes, whoever played them, and the response acts
at every step on the embedding of that context and the current episode's last K steps,
greedily. It holds no belief over the library's types and raises no novelty flag, so its rows
have returns only.
"""

from __future__ import annotations

from collections import deque
from dataclasses import fields

import numpy as np
import torch
from tqdm import tqdm

from detection.experiment import ExperimentConfig, RunPlan
from detection.rollouts import EpisodeLog
from learning.in_context import (
    Episodes,
    InContextModel,
    context_inputs,
    features_of,
    step_tokens,
    window_inputs,
)
from learning.infra.processes import torch_threads
from learning.library import Library
from learning.networks import POLICY_FEATURE_DIM, PolicyFeatures
from sim.plugins import load_plugins
from sim.vector import VectorPredatorPrey

ROWS = {"senses": "in-context", "actions": "in-context-actions"}
"""The protocol's row of a model by what it reads; the second is a reference."""


def _episodes(played, features: np.ndarray, teams: np.ndarray,
              labels: np.ndarray | None = None) -> Episodes:
    """N played episodes as `Episodes`, episode-major, with their observations' `features`
    (N, T + 1, POLICY_FEATURE_DIM); each step labelled with the action played unless
    `labels` (T, N) are given."""
    actions = played.actions.T.copy()
    return Episodes(features, actions, played.rewards.T.astype(np.float32),
                    np.swapaxes(played.predator_actions, 0, 1).copy(), teams,
                    actions if labels is None else labels.T.copy())


def _sampled_episodes(library: Library, k: int, episodes: int, seed: int) -> Episodes:
    """Response k sampling against team k in `episodes` worlds, each step labelled with the
    response's most probable action on the history played."""
    name = library.names[k]
    seeds = np.random.SeedSequence(seed, spawn_key=(k,)).generate_state(episodes + 1)
    vec = VectorPredatorPrey(episodes, config=library.world)
    obs, info = vec.reset(seed=seeds[1:].astype(np.int64).tolist(),
                          options={"opponent": [name] * episodes})
    sampler = library[name].agent(greedy=False, seed=int(seeds[0]))
    greedy = library[name].agent()
    sampler.reset(episodes)
    greedy.reset(episodes)
    log = EpisodeLog(vec, obs, info["vision"])
    labels = np.empty_like(log.actions)
    rows, prev = np.arange(episodes), np.full(episodes, -1)
    for t in range(vec.config.episode_steps):
        labels[t] = greedy.act_in(rows, log.obs[t], prev)
        log.actions[t] = prev = sampler.act(log.obs[t])
        log.step(vec, t)
    played = log.played()
    return _episodes(played, features_of(np.swapaxes(played.obs, 0, 1), library.world),
                     np.full(episodes, k), labels)


@torch_threads(1)
def collect_episodes(library: Library, episodes: int, seed: int, *,
                     progress: bool = True) -> Episodes:
    """`episodes` episodes of each library response against its own team: the response
    samples its actions as it did in training (z and a drawn, so that the episodes reach
    the states a greedy copy strays into), and each step's label is its most probable
    action there."""
    parts = [_sampled_episodes(library, k, episodes, seed)
             for k in tqdm(range(len(library.names)), desc="in-context dataset",
                           disable=not progress)]
    return Episodes(*(np.concatenate([getattr(p, f.name) for p in parts])
                      for f in fields(Episodes)))


def check_model(model: InContextModel, library: Library) -> None:
    """Refuse, in one line, a model trained on other teams than the library's."""
    if model.teams != library.names:
        raise ValueError(f"the in-context model was trained on {', '.join(model.teams)}, not "
                         f"on the library's types ({', '.join(library.names)})")


@torch.no_grad()
@torch_threads(1)
def play_in_context(model: InContextModel, library: Library, config: ExperimentConfig,
                    interval: int, *, progress: bool = True) -> np.ndarray:
    """(runs, episodes) the episodic rewards of the model in every run of the block
    `interval` of `config` (its schedules and layouts, as every detector's)."""
    if config.switch_steps is not None:
        raise ValueError("the in-context baseline plays switches at episode starts only")
    check_model(model, library)
    plan = RunPlan.of(library, config, interval, range(config.runs))
    n, episodes, steps = plan.types.shape
    c, h = model.config.context_episodes, model.config.segment_steps
    contexts = [deque(maxlen=c) for _ in range(n)]
    rewards = np.zeros((n, episodes))
    read = PolicyFeatures(library.world)  # the features of an observation, once per step
    for e in tqdm(range(episodes), desc=f"{ROWS[model.config.reads]}, interval {interval}",
                  disable=not progress):
        vec = VectorPredatorPrey(n, config=library.world)
        obs, info = vec.reset(seed=plan.layout_seeds[:, e].tolist(),
                              options={"opponent": [plan.names[i] for i in plan.types[:, e, 0]]})
        log = EpisodeLog(vec, obs, info["vision"])
        e_ctx = model.encoder(*context_inputs([list(q) for q in contexts], model.config,
                                              [[steps - h] * len(q) for q in contexts]))
        features = np.zeros((n, steps + 1, POLICY_FEATURE_DIM), np.float32)
        actions = np.zeros((n, steps), np.int64)
        to_go = np.zeros((n, steps), np.float32)
        to_go[:, 0] = model.target_return
        for t in range(steps):
            features[:, t] = read.numpy(log.obs[t])
            if t:
                to_go[:, t] = to_go[:, t - 1] - log.rewards[t - 1]
            inputs = window_inputs(features, actions, to_go, np.full(n, t),
                                   model.config.window)
            actions[:, t] = model.response(e_ctx, *inputs)[:, -1].argmax(-1).numpy()
            log.actions[t] = actions[:, t]
            log.step(vec, t)
        played = log.played()
        features[:, steps] = read.numpy(log.obs[steps])
        episode = _episodes(played, features, np.zeros(n, np.int64))
        for run, tokens in enumerate(step_tokens(episode, model.config.reads)):
            contexts[run].append(tokens)
        rewards[:, e] = played.episodic_rewards
    return rewards


def play_in_worker(model: InContextModel, library: Library, config: ExperimentConfig,
                   interval: int, *, progress: bool = False) -> np.ndarray:
    """`play_in_context` in a process of its own, which starts with the built-in opponents
    only."""
    load_plugins(config.opponent_plugins)
    return play_in_context(model, library, config, interval, progress=progress)
