"""The signals of a played episode, computed once per shared world for the detectors that
need them, then handed to every detector that played that world (`detection.signals`).

The signals of the K shared worlds come as columns ({name: (K,) values}; `world_signals`); a
detector's column of them (`per_detector`) becomes its `EpisodeSignals`
(`detector_signals`). Each is computed only for the worlds whose detectors need it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from detection.offline import OfflineContext
from detection.planning import candidate_moves, move_densities, scored_under
from detection.rollouts import (
    PlayedEpisodes,
    planning_similarity,
    reconstruction_accuracy,
    reconstructions,
    sightings,
)
from detection.signals import EpisodeSignals, MoveEvidence
from learning.agent import Agent


def detector_signals(signals: dict[str, np.ndarray],
                     policies: np.ndarray) -> list[EpisodeSignals]:
    """Every detector's `EpisodeSignals` from its column of `per_detector`'s signals."""
    return [EpisodeSignals(
        policy=int(policies[w]), reward=float(signals["reward"][w]),
        caught=bool(signals["caught"][w]), accuracy=float(signals["accuracy"][w]),
        similarity=float(signals["similarity"][w]),
        library_accuracy=signals["library_accuracy"][w], sightings=signals["sightings"][w],
        moves=_evidence(signals, "moves", w), ideal=_evidence(signals, "ideal", w))
        for w in range(len(policies))]


def _evidence(signals: dict[str, np.ndarray], signal: str, w: int) -> MoveEvidence | None:
    """World w's `MoveEvidence` of "moves" or "ideal", if its detector needs it."""
    if signals[signal][w] is None:
        return None
    seen = signals["moves_seen"][w]
    return MoveEvidence(signals[signal][w], float(signals[f"{signal}_none"][w]),
                        None if math.isnan(seen) else int(seen))


def world_signals(
    played: PlayedEpisodes,
    agents: Sequence[Agent],
    policies: np.ndarray,
    wants: dict[str, np.ndarray],
    similarity_rows: np.ndarray,
    offline: OfflineContext,
    candidates: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """The signals of every world's episode that some detector needs (NaN elsewhere; None for
    the per-world arrays: sightings, library accuracies and move likelihoods); `candidates`,
    the synced planning world's predictions of the worlds that want moves scored, if the
    episode's player has them already (`move_signals`)."""
    n = len(policies)
    signals: dict[str, np.ndarray] = {
        "reward": played.episodic_rewards, "caught": played.caught,
        "accuracy": np.full(n, math.nan), "similarity": np.full(n, math.nan),
        "moves_none": np.full(n, math.nan), "ideal_none": np.full(n, math.nan),
        "moves_seen": np.full(n, math.nan),
        **{s: np.empty(n, dtype=object)
           for s in ("sightings", "library_accuracy", "moves", "ideal")}}
    own = wants["accuracy"] | wants["similarity"]  # read with x of the policy played
    recon, library_accuracy = reconstructions(agents, played, np.where(own, policies, -1),
                                              wants["library_accuracy"])
    if own.any():
        accuracy = reconstruction_accuracy(played, recon)
        signals["accuracy"] = np.where(wants["accuracy"], accuracy, math.nan)
        if len(similarity_rows):
            q, predicted = planning_similarity(played, recon)
            signals["similarity"][similarity_rows] = q
            signals["planning_prey_positions"] = predicted  # (T, len(similarity_rows), 2)
    for w in np.flatnonzero(wants["library_accuracy"]).tolist():
        signals["library_accuracy"][w] = library_accuracy[w]
    if wants["sightings"].any():
        world = offline.library.world
        owner, features, actions = sightings(played, world.predator_speed * world.dt)
        mine = wants["sightings"][owner]  # only the Deep BPR+ worlds' sightings
        l_t = offline.sightings.log_likelihoods(owner[mine], features[mine], actions[mine], n)
        for w in np.flatnonzero(wants["sightings"]).tolist():
            signals["sightings"][w] = l_t[w]
    for signal, values in move_signals(played, wants, offline, candidates).items():
        for w, v in values.items():
            signals[signal][w] = v[0] if signal.endswith("_none") else v
    return signals


def move_signals(
    played: PlayedEpisodes,
    wants: dict[str, np.ndarray],
    offline: OfflineContext,
    candidates: np.ndarray | None = None,
) -> dict[str, dict[int, np.ndarray | float]]:
    """The move log-likelihoods in the synced planning world, {signal: {world: (n,)}}: under
    every type's move model ("moves", `OfflineModels.move_models`) and every type's scripted
    policy ("ideal"), each for the worlds that want it, with their "none of these" ("moves_none",
    "ideal_none": floats), and how many predator moves the prey saw ("moves_seen": a count for
    each of those worlds). All score the same planned moves: `candidates` (T, M, 3, 5, 2), of
    those M worlds in order, or `candidate_moves` of their episodes."""
    rows = np.flatnonzero(wants["moves"] | wants["ideal"])
    if not len(rows):
        return {}
    world = offline.library.world
    obs = played.obs[:, rows]
    if candidates is None:
        candidates = candidate_moves(obs, played.actions[:, rows], world)
    densities = move_densities(candidates, obs, offline.models.move_noise, world)
    moves = densities.seen  # (T, M, 3) the moves that are scored
    seen = moves.sum(axis=(0, 2))
    out: dict[str, dict[int, np.ndarray | float]] = {
        "moves_seen": {int(w): float(seen[m]) for m, w in enumerate(rows)}}
    for signal in ("moves", "ideal"):
        mine = np.flatnonzero(wants[signal][rows])  # each signal where it is wanted
        if not len(mine):
            continue
        probs, floor = offline.move_models_of(signal, obs[:-1, mine], moves[:, mine])
        for name, per_step in scored_under(densities.of_worlds(mine), probs, signal,
                                           floor=floor).items():
            out[name] = {int(rows[m]): _over_steps(per_step[:, :, j])
                         for j, m in enumerate(mine.tolist())}
    return out


def _over_steps(values: np.ndarray) -> np.ndarray:
    """(n,) sums of (n, T) per-step values, in the same order whatever the batch's width."""
    return np.ascontiguousarray(values).sum(axis=1)


def per_detector(
    signals: dict[str, np.ndarray], key_of: np.ndarray, key_fork: np.ndarray,
    wants: dict[str, np.ndarray],
) -> dict[str, np.ndarray]:
    """The signals of the played (run, policy) episodes, given to every world that played one;
    a signal a world's detector does not need is NaN (None for sightings) there."""
    out = {"reward": signals["reward"][key_of], "caught": signals["caught"][key_of],
           "accuracy": np.where(wants["accuracy"], signals["accuracy"][key_of], math.nan),
           "similarity": np.where(wants["similarity"], signals["similarity"][key_of], math.nan),
           "sightings": np.where(wants["sightings"], signals["sightings"][key_of], None),
           **{f"{s}_none": np.where(wants[s], signals[f"{s}_none"][key_of], math.nan)
              for s in ("moves", "ideal")},
           "moves_seen": np.where(wants["moves"] | wants["ideal"],
                                  signals["moves_seen"][key_of], math.nan),
           **{s: np.where(wants[s], signals[s][key_of], None)
              for s in ("library_accuracy", "moves", "ideal")}}
    if "planning_prey_positions" in signals:
        forked = np.searchsorted(key_fork, key_of[wants["similarity"]])
        out["planning_prey_positions"] = signals["planning_prey_positions"][:, forked]
    return out
