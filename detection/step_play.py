"""One episode of step-level detectors (`detection.detectors.StepDetector`), each in its own world.

A step-level detector may switch the response at any step, so its episode is its own: it
cannot share a played episode with the detectors that chose the same policy for the whole
episode. Every agent of the library reads every world's trajectory at every step (its encoder
fed the actions really taken), so that any of them can take over mid-episode; the one the
detector chose acts. After each step the detector gets that step's signals: the seen moves
scored in the synced planning world (`detection.planning`) under every type's move model
(`detection.move_models`) or every scripted policy, and Deep BPR+'s models'
log-probabilities of the moves read off the displacements.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from detection.detectors import EpisodeSignals, StepDetector, StepSignals, checked_policy
from detection.ideal import move_probabilities
from detection.models import OfflineModels
from detection.planning import SyncedPlanner, scored_moves
from detection.rollouts import EpisodeLog, PlayedEpisodes, sightings_in
from detection.sighting_models import SightingModels
from learning.agent import Agent
from learning.library import Library
from sim.vector import VectorPredatorPrey

_STEP_FIELDS = {"moves": "move_log_likelihood", "ideal": "ideal_log_likelihood",
                "moves_none": "move_none_log_likelihood",
                "ideal_none": "ideal_none_log_likelihood"}
"""The `StepSignals` field of each scored-move signal."""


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
    novel: np.ndarray
    """(N, T) each detector's "none of these" flag after every step's update."""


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
    names: Sequence[str] | None = None,
) -> StepEpisode:
    """Play one episode in one world per detector, and update each detector at every step and
    at the end (`StepDetector`).

    Args:
        seeds: (N,) the worlds' layout seeds.
        types: (N, T) the predators' policy (index into `names`) at every step.
        names: the opponents `types` index: the library's types, then any it does not hold
            (`library.names` by default).
        keep_synced: keep the synced planning world's predictions (for a recording).
    """
    world = library.world
    names = library.names if names is None else names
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
    policies = np.empty((n, steps), dtype=np.int64)
    beliefs = np.empty((n, steps, len(library.names)))
    novel = np.zeros((n, steps), dtype=bool)
    log = EpisodeLog(vec, obs, vision)
    synced = np.full((n, steps, 3, 5, 2), np.nan) if keep_synced else None
    for d in detectors:
        checked_policy(d, d.choose())
    groups = _groups(detectors)
    for t in range(steps):
        if t and (types[:, t] != types[:, t - 1]).any():
            vec.switch_opponents([names[k] for k in types[:, t]])
        for cls, members in groups:
            chosen = cls.choose_steps([detectors[w] for w in members])
            policies[members, t] = [checked_policy(detectors[w], c)
                                    for w, c in zip(members, chosen, strict=True)]
        actions = np.stack([agent.act(obs) for agent in agents])[policies[:, t], rows]
        for agent in agents:
            agent.took(actions)
        log.actions[t] = actions
        info = log.step(vec, t)
        next_obs = log.obs[t + 1]
        step, predicted = _step_signals(planner, planned, obs, actions, next_obs, vision,
                                        info["vision"], wants, models, rho, library)
        if synced is not None:
            synced[planned, t] = predicted
        signals = [StepSignals(t, int(policies[w, t]), float(log.rewards[t, w]),
                               **{k: v[w] for k, v in step.items()}) for w in range(n)]
        for cls, members in groups:
            group = [detectors[w] for w in members]
            cls.update_steps(group, [signals[w] for w in members])
            beliefs[members, t] = cls.beliefs(group)
            novel[members, t] = [d.novel() for d in group]
        obs, vision = next_obs, info["vision"]
    played = log.played()
    u, caught = played.episodic_rewards, played.caught
    for w, d in enumerate(detectors):
        d.update(EpisodeSignals(policy=int(policies[w, -1]), reward=float(u[w]),
                                caught=bool(caught[w])))
    return StepEpisode(u, beliefs.argmax(axis=2), policies, beliefs, caught, played, synced,
                       novel)


def _groups(detectors: Sequence[StepDetector]) -> list[tuple[type[StepDetector], list[int]]]:
    """The detectors' indices by class and offline models, in order of first appearance: the
    groups that `StepDetector.choose_steps` and `update_steps` take at once."""
    groups: dict[tuple[type, int], list[int]] = {}
    for w, d in enumerate(detectors):
        groups.setdefault((type(d), id(d.models)), []).append(w)
    return [(cls, rows) for (cls, _), rows in groups.items()]


def _step_signals(
    planner: SyncedPlanner | None,
    planned: np.ndarray,
    obs: np.ndarray,
    actions: np.ndarray,
    next_obs: np.ndarray,
    vision: np.ndarray,
    next_vision: np.ndarray,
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
        learned = (models.move_models.move_probabilities(obs[planned])[:, None]
                   if wants["moves"].any() else None)
        exact = (move_probabilities(obs[planned], library.names, world)[:, None]
                 if wants["ideal"].any() else None)
        scored = scored_moves(candidates, pair, models.move_noise, world, learned=learned,
                              exact=exact)
        for signal, values in scored.items():
            none = signal.endswith("_none")  # one float: "none of these"
            column = [None] * n
            for m, w in enumerate(planned.tolist()):
                if wants[signal.removesuffix("_none")][w]:
                    column[w] = float(values[0, 0, m]) if none else values[:, 0, m]
            out[_STEP_FIELDS[signal]] = column
    if wants["sightings"].any():
        owner, features, moves = sightings_in(np.stack([obs, next_obs]),
                                              np.stack([vision, next_vision]),
                                              world.predator_speed * world.dt)
        logp = rho.log_probs(features)[:, np.arange(len(moves)), moves].T  # (M, n_tau)
        out["sighting_log_probs"] = [logp[owner == w] if wants["sightings"][w] else None
                                     for w in range(n)]
    return out, candidates[0]
