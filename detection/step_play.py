"""One episode of step-level detectors (`detection.detectors.StepDetector`), each in its own world.

A step-level detector may switch the response at any step, so its episode is its own: it
cannot share a played episode with the detectors that chose the same policy for the whole
episode. Every agent of the library reads every world's trajectory at every step (its encoder
fed the actions really taken), so that any of them can take over mid-episode; the one the
detector chose acts. After each step the detector gets that step's signals: the seen moves
scored in the synced planning world (`detection.planning`) under every opponent model or
every scripted policy, and Deep BPR+'s models' log-probabilities of the moves read off the
displacements.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from detection.detectors import EpisodeSignals, StepDetector, StepSignals, checked_policy
from detection.ideal import move_probabilities
from detection.models import OfflineModels
from detection.planning import SyncedPlanner, move_log_likelihoods
from detection.rollouts import PlayedEpisodes, sightings_in
from detection.sighting_models import SightingModels
from learning.agent import Agent
from learning.library import Library
from sim.vector import VectorPredatorPrey


@dataclass(frozen=True)
class StepEpisode:
    """What the worlds of one step-level episode gave, world-major."""

    rewards: np.ndarray
    """(N,) u, summed step after step."""
    detected: np.ndarray
    """(N, T) int the argmax of each detector's belief after every step's update."""
    policies: np.ndarray
    """(N, T) the response that acted at every step."""
    beliefs: np.ndarray
    """(N, T, n_types) the beliefs after every step's update."""
    caught: np.ndarray
    """(N,) whether any predator touched the prey."""
    played: PlayedEpisodes
    """The worlds' episodes as the episode-level path gives them (for observers)."""
    synced: np.ndarray | None
    """(N, T, 3, 5, 2) where the synced planning world put each seen predator after each of
    its moves (NaN where it did not plan: no move to score, or a detector that reads none);
    only if asked for (`keep_synced`)."""


def play_step_episode(
    detectors: Sequence[StepDetector],
    agents: Sequence[Agent],
    library: Library,
    models: OfflineModels,
    rho: SightingModels,
    seeds: Sequence[int],
    types: np.ndarray,
    *,
    keep_synced: bool = False,
) -> StepEpisode:
    """Play one episode in one world per detector, and update each detector at every step and
    at the end (`StepDetector`).

    Args:
        seeds: (N,) the worlds' layout seeds.
        types: (N, T) the predators' policy (index into `library.names`) at every step.
        keep_synced: keep the synced planning world's predictions (for a recording).
    """
    world = library.world
    names = library.names
    n, steps = types.shape
    vec = VectorPredatorPrey(n, config=world)
    obs, info = vec.reset(seed=list(seeds), options={"opponent": [names[k] for k in types[:, 0]]})
    vision = info["vision"]
    for agent in agents:
        agent.reset(n)
    wants = {s: np.array([s in d.needs for d in detectors]) for s in ("moves", "ideal",
                                                                        "sightings")}
    planned = np.flatnonzero(wants["moves"] | wants["ideal"])
    planner = SyncedPlanner(world, obs[planned]) if len(planned) else None
    rows = np.arange(n)
    rewards = np.zeros((steps, n))
    policies = np.empty((n, steps), dtype=np.int64)
    beliefs = np.empty((n, steps, len(names)))
    all_obs = np.empty((steps + 1, n, obs.shape[1]), dtype=np.float32)
    all_actions = np.empty((steps, n), dtype=np.int64)
    predator_actions = np.empty((steps, n, 3), dtype=np.int64)
    collisions = np.empty((steps, n, 3), dtype=bool)
    all_vision = np.empty((steps + 1, n, 3), dtype=bool)
    positions = np.empty((steps + 1, n, 6, 2))
    positions[:, :, 4:] = vec.batch.obstacle_positions
    positions[0, :, :4] = vec.batch.agent_positions
    all_obs[0], all_vision[0] = obs, vision
    synced = np.full((n, steps, 3, 5, 2), np.nan) if keep_synced else None
    for d in detectors:
        checked_policy(d, d.choose())
    for t in range(steps):
        if t and (types[:, t] != types[:, t - 1]).any():
            vec.switch_opponents([names[k] for k in types[:, t]])
        policies[:, t] = [checked_policy(d, d.choose_step()) for d in detectors]
        actions = np.stack([agent.act(obs) for agent in agents])[policies[:, t], rows]
        for agent in agents:
            agent.took(actions)
        probs = (np.stack([agent.predator_probabilities()[planned] for agent in agents])
                 if wants["moves"].any() else None)
        next_obs, rewards[t], _, _, info = vec.step(actions)
        all_obs[t + 1], all_actions[t], all_vision[t + 1] = next_obs, actions, info["vision"]
        predator_actions[t], collisions[t] = info["predator_actions"], info["collisions"]
        positions[t + 1, :, :4] = vec.batch.agent_positions
        step, predicted = _step_signals(planner, planned, obs, actions, next_obs, vision,
                                        info["vision"], probs, wants, models, rho, library)
        if synced is not None:
            synced[planned, t] = predicted
        for w, d in enumerate(detectors):
            d.update_step(StepSignals(t, int(policies[w, t]), float(rewards[t, w]),
                                      **{k: v[w] for k, v in step.items()}))
            beliefs[w, t] = d.belief()
        obs, vision = next_obs, info["vision"]
    played = PlayedEpisodes(all_obs, all_actions, predator_actions, rewards, collisions,
                            all_vision, positions, None, np.zeros(0, np.int64))
    u, caught = played.episodic_rewards, played.caught
    for w, d in enumerate(detectors):
        d.update(EpisodeSignals(policy=int(policies[w, -1]), reward=float(u[w]),
                                caught=bool(caught[w])))
    return StepEpisode(u, beliefs.argmax(axis=2), policies, beliefs, caught, played, synced)


def _step_signals(
    planner: SyncedPlanner | None,
    planned: np.ndarray,
    obs: np.ndarray,
    actions: np.ndarray,
    next_obs: np.ndarray,
    vision: np.ndarray,
    next_vision: np.ndarray,
    probs: np.ndarray | None,
    wants: dict[str, np.ndarray],
    models: OfflineModels,
    rho: SightingModels,
    library: Library,
) -> tuple[dict[str, list], np.ndarray]:
    """{StepSignals field: one value per world} of the signals some world wants (None where
    its detector does not), and the synced planning world's (M, 3, 5, 2) predictions of the
    M `planned` worlds."""
    n = len(obs)
    world = library.world
    out: dict[str, list] = {}
    candidates = np.full((1, len(planned), 3, 5, 2), np.nan)
    if planner is not None:
        pair = np.stack([obs[planned], next_obs[planned]])
        candidates = planner.predict(obs[planned], actions[planned], next_obs[planned])[None]
        scored = {}
        if probs is not None:
            scored["move_log_likelihood"] = ("moves", move_log_likelihoods(
                candidates, pair, probs[:, None], models.move_noise, world)[:, 0])
        if wants["ideal"].any():
            exact = move_probabilities(obs[planned], library.names, world)[:, None]
            scored["ideal_log_likelihood"] = ("ideal", move_log_likelihoods(
                candidates, pair, exact, models.move_noise, world, floor=0.0)[:, 0])
        for field, (signal, values) in scored.items():
            column = [None] * n
            for m, w in enumerate(planned.tolist()):
                if wants[signal][w]:
                    column[w] = values[:, m]
            out[field] = column
    if wants["sightings"].any():
        owner, features, moves = sightings_in(np.stack([obs, next_obs]),
                                              np.stack([vision, next_vision]),
                                              world.predator_speed * world.dt)
        logp = rho.log_probs(features)[:, np.arange(len(moves)), moves].T  # (M, n_tau)
        out["sighting_log_probs"] = [logp[owner == w] if wants["sightings"][w] else None
                                     for w in range(n)]
    return out, candidates[0]
