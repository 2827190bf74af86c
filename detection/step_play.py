"""One episode of a block of runs, step-level detectors (`StepDetector`) following the worlds
that the episode-level detectors share, and forking them where they switch.

An episode is a function of (run, episode, the response at every step) alone: the layout, the
schedule and the predators' noise come from the run's seeds, the agents are deterministic and
every world's bits are its own whatever the batch. So a step-level detector that starts with
response pi plays the shared world of (run, pi), as the episode-level detectors that chose pi
do, and only at the step where it chooses another response does it need a world of its own:
a fork of the one it was in, taken there (`VectorPredatorPrey.fork`, bit for bit), with every
agent's memory of it (`learning.agent.Agent.fork`). Detectors in one world that choose alike
stay together; a world no episode-level detector plays switches in place for one of them.

Any agent of the library can take over a world mid-episode with a memory of its whole
trajectory (its encoder fed the actions really taken): an agent's memory of a world is brought
up to date from the episode's log when it is about to act there (`learning.agent.Agent.
remember`, then `act_in`; each world with the bits it has among all), so an agent that never
acts in a world never reads it. The one the world's response names acts (in the worlds that
only episode-level detectors play, too). The step's signals are computed once per world and
given to each detector there (only those it `needs`): the seen moves scored in the synced
planning world (`detection.planning`) under every type's move model (`detection.move_networks`)
or every scripted policy, and Deep BPR+'s models' log-probabilities of the moves read off the
displacements. The synced planning world's predictions of the shared worlds that episode-level
detectors score (`bayes-lab-sync`, `ideal-observer`) come from the same step-by-step prediction.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from itertools import groupby

import numpy as np

from detection.ideal import move_probabilities
from detection.kernels import DetectorBatch, checked_policy
from detection.planning import SyncedPlanner, scored_moves, seen_moves
from detection.rollouts import EpisodeLog, PlayedEpisodes, sightings_in
from detection.sighting_networks import SightingModels
from detection.signal_models import OfflineModels
from detection.signals import STEP_SIGNALS, EpisodeSignals, MoveEvidence, StepSignals
from learning.agent import Agent
from learning.library import Library
from sim.vector import VectorPredatorPrey


@dataclass(frozen=True)
class StepEpisode:
    """What one episode gave the step-level detectors, detector-major."""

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
    """Each detector's episode as the episode-level path gives them (for observers)."""
    synced: np.ndarray | None
    """(N, T, 3, 5, 2) where the synced planning world put each seen predator after each of
    its moves (NaN where it did not plan: no move to score, or a detector that reads none);
    only if asked for (`keep_synced`)."""
    novel: np.ndarray
    """(N, T) each detector's "none of these" flag after every step's update."""


@dataclass(frozen=True)
class SharedEpisode:
    """One episode of K shared worlds and of the step-level detectors that followed them."""

    played: PlayedEpisodes
    """The K shared worlds' episodes (with the fork of their start, if asked for)."""
    candidates: np.ndarray
    """(T, M, 3, 5, 2) the synced planning world's predictions (`SyncedPlanner.predict`) of
    the shared worlds `planned` at every step."""
    step: StepEpisode


def first_choices(detectors: DetectorBatch) -> np.ndarray:
    """(N,) the response each step-level detector starts the episode with: `choose` (its
    episode-level choice, which starts its episode), then the first step's `choose_step`."""
    for d in detectors.detectors:
        checked_policy(d, d.choose())
    return detectors.choices(per_step=True)


def _step_signals_of(needs: frozenset[str], t: int, policy: int, reward: float,
                     step: dict[str, list], world: int) -> StepSignals:
    """A detector's `StepSignals` from its world's column of `_step_signals`: only the signals
    it `needs`."""
    given: dict[str, object] = {}
    for signal in needs & set(STEP_SIGNALS):
        given[signal] = (step[signal][world] if signal == "sightings" else
                         MoveEvidence(step[signal][world], step[f"{signal}_none"][world]))
    return StepSignals(t, policy, reward, **given)


def play_shared_episode(
    vec: VectorPredatorPrey,
    agents: Sequence[Agent],
    policies: np.ndarray,
    seeds: Sequence[int],
    types: np.ndarray,
    detectors: DetectorBatch,
    starts: np.ndarray,
    first: np.ndarray,
    held: np.ndarray,
    library: Library,
    models: OfflineModels,
    rho: SightingModels,
    *,
    fork_worlds: np.ndarray,
    planned: np.ndarray,
    names: Sequence[str],
    keep_synced: bool = False,
) -> SharedEpisode:
    """Play one episode in the K worlds of `vec` and in the forks the step-level detectors
    take; update each step-level detector at every step and at the end.

    Args:
        vec: K worlds (reset here with `seeds` and the predators of `types`' first column).
        agents: one agent per library policy.
        policies: (K,) the response each world starts with (`agents` index).
        seeds: (K,) the worlds' layout seeds.
        types: (K, T) the predators' policy (index into `names`) at every step.
        detectors: the N step-level detectors, each started by `first_choices`.
        starts: (N,) the world each starts in, and first (N,) its first choice: the response
            of that world.
        held: (K,) the worlds that episode-level detectors play: their response never changes.
        fork_worlds: these worlds are also forked at the start (env_p, as `play_episodes`).
        planned: the worlds whose synced planning episode-level detectors read (`candidates`).
        names: the opponents `types` index: the library's types, then any it does not hold.
        keep_synced: keep the synced planning world's predictions (for a recording).
    """
    world = library.world
    k, steps = types.shape
    n = len(detectors)
    obs, info = vec.reset(seed=list(seeds), options={"opponent": [names[x] for x in types[:, 0]]})
    start = vec.fork(fork_worlds) if len(fork_worlds) else None
    log = EpisodeLog(vec, obs, info["vision"], capacity=k + n)  # each detector forks once at most
    # Row i of the log is world i: the K shared ones (`vec`), then the forks in the order
    # taken (`forked`, row k + j its world j).
    forked: VectorPredatorPrey | None = None
    row_policy = np.concatenate([policies, np.zeros(n, dtype=np.int64)])
    # The shared world each row descends from: its run's predators and obstacles.
    root = np.concatenate([np.arange(k), np.zeros(n, dtype=np.int64)])
    held = np.concatenate([held, np.zeros(n, dtype=bool)])  # a fork is held by no one
    rows = k
    row_of = np.asarray(starts, dtype=np.int64).copy()
    for agent in agents:  # every agent may act in every world, row i of the log
        agent.reset(k)
    # read[j, i]: the step whose observation agent j's memory of row i reads next.
    read = np.zeros((len(agents), k + n), dtype=np.int64)
    need = {s: np.array([s in d.needs for d in detectors.detectors]) for s in STEP_SIGNALS}
    plans = need["moves"] | need["ideal"]
    planner = SyncedPlanner(world, obs) if plans.any() or len(planned) else None
    ep_candidates = np.full((steps, len(planned), 3, 5, 2), np.nan)

    chosen = np.zeros((n, steps), dtype=np.int64)
    beliefs = np.empty((n, steps, len(library.names)))
    novel = np.zeros((n, steps), dtype=bool)
    synced = np.full((n, steps, 3, 5, 2), np.nan) if keep_synced else None
    for t in range(steps):
        choice = first if t == 0 else detectors.choices(per_step=True)
        chosen[:, t] = choice
        # Forks: detectors whose choice is not their world's response leave it.
        forks: list[tuple[int, int]] = []  # (source row, new row)
        for row in np.unique(row_of[choice != row_policy[row_of]]).tolist():
            members = np.flatnonzero(row_of == row)
            wanted = choice[members]
            if not held[row] and not (wanted == row_policy[row]).any():
                row_policy[row] = wanted[0]  # one of them takes the world over
            for q in np.unique(wanted[wanted != row_policy[row]]).tolist():
                row_of[members[wanted == q]] = rows
                row_policy[rows], root[rows] = q, root[row]
                forks.append((row, rows))
                rows += 1
        if forks:
            sources = np.array([s for s, _ in forks])
            new = np.array([r for _, r in forks])
            log.fork(sources, new, t)
            for agent in agents:
                agent.fork(sources)
            read[:, new] = read[:, sources]
            for is_fork, run in groupby(sources.tolist(), key=lambda r: r >= k):
                origin = forked if is_fork else vec
                local = [r - k if is_fork else r for r in run]
                if forked is None:
                    forked = origin.fork(local)
                else:
                    forked.append_forks(origin, local)
        actions = np.empty(rows, dtype=np.int64)
        for j, agent in enumerate(agents):
            mine = np.flatnonzero(row_policy[:rows] == j)
            if len(mine):
                actions[mine] = _act_in(agent, read[j], mine, log, t)
        log.actions[t, :rows] = actions
        for part, part_rows in ((vec, np.arange(k)), (forked, np.arange(k, rows))):
            if part is None:
                continue
            now = types[root[part_rows], t]
            if t and (now != types[root[part_rows], t - 1]).any():
                part.switch_opponents([names[x] for x in now])
            log.step(part, t, part_rows)
        # The synced planning world, once per world: the followed worlds whose detectors plan,
        # and the shared worlds the episode-level detectors score.
        plan_rows = np.union1d(row_of[plans], planned).astype(np.int64)
        candidates = np.full((len(plan_rows), 3, 5, 2), np.nan)
        if planner is not None:
            candidates = planner.predict(log.obs[t, plan_rows], actions[plan_rows],
                                         log.obs[t + 1, plan_rows],
                                         worlds=root[plan_rows])
            ep_candidates[t] = candidates[np.searchsorted(plan_rows, planned)]
        followed = np.unique(row_of)
        at = np.searchsorted(followed, row_of)
        wants = {s: np.zeros(len(followed), dtype=bool) for s in need}
        for s, rows_needing in need.items():
            np.logical_or.at(wants[s], at, rows_needing)
        step = _step_signals(followed, wants, plan_rows, candidates, log, t, models, rho,
                             library)
        rewards = log.rewards[t, row_of].tolist()
        detectors.update_step([_step_signals_of(d.needs, t, c, u, step, a) for d, c, u, a
                               in zip(detectors.detectors, choice.tolist(), rewards,
                                      at.tolist(), strict=True)])
        beliefs[:, t] = detectors.beliefs()
        novel[:, t] = detectors.novel()
        if synced is not None:
            synced[plans, t] = candidates[np.searchsorted(plan_rows, row_of[plans])]
    played = log.played(count=rows)
    u, caught = played.episodic_rewards, played.caught
    for w, d in enumerate(detectors.detectors):
        d.update(EpisodeSignals(policy=int(chosen[w, -1]), reward=float(u[row_of[w]]),
                                caught=bool(caught[row_of[w]])))
    shared = log.played(start, np.asarray(fork_worlds, dtype=np.int64), count=k)
    mine = StepEpisode(u[row_of], beliefs.argmax(axis=2), chosen, beliefs, caught[row_of],
                       played.select(row_of), synced, novel)
    return SharedEpisode(shared, ep_candidates, mine)


def _act_in(agent: Agent, read: np.ndarray, rows: np.ndarray, log: EpisodeLog,
            t: int) -> np.ndarray:
    """`agent`'s actions at step t in the worlds `rows`, its memory of each first brought up
    to step t from `log` (the observations, and the actions really taken) from the step it
    reads next there (`read`, updated)."""
    behind = rows[read[rows] < t]
    for start in np.unique(read[behind]).tolist():
        caught = behind[read[behind] == start]
        agent.remember(caught, log.obs[start:t, caught], _previous(log, start, t, caught))
    read[rows] = t + 1
    return agent.act_in(rows, log.obs[t, rows], _previous(log, t, t + 1, rows)[0])


def _previous(log: EpisodeLog, start: int, stop: int, rows: np.ndarray) -> np.ndarray:
    """(stop - start, R) the prey's previous action at steps start..stop - 1 of `rows` (-1 at
    the episode's first)."""
    prev = log.actions[max(start - 1, 0):stop - 1, rows]
    return prev if start else np.concatenate([np.full((1, len(rows)), -1), prev])


def _step_signals(
    followed: np.ndarray,
    wants: dict[str, np.ndarray],
    plan_rows: np.ndarray,
    candidates: np.ndarray,
    log: EpisodeLog,
    t: int,
    models: OfflineModels,
    rho: SightingModels,
    library: Library,
) -> dict[str, list]:
    """{step signal: one value per world of `followed`} of the signals that some detector in
    that world `wants` (None where none does); `candidates` are the planning world's
    predictions of the worlds `plan_rows`."""
    world = library.world
    obs, next_obs = log.obs[t, followed], log.obs[t + 1, followed]
    out: dict[str, list] = {}
    planning = np.flatnonzero(wants["moves"] | wants["ideal"])
    if len(planning):
        pair = np.stack([obs[planning], next_obs[planning]])
        learned = (models.move_models.move_probabilities(obs[planning],
                                                         seen_moves(pair, world)[0])[:, None]
                   if wants["moves"].any() else None)  # only the moves that are scored
        exact = (move_probabilities(obs[planning], library.names, world)[:, None]
                 if wants["ideal"].any() else None)
        scored = scored_moves(candidates[np.searchsorted(plan_rows, followed[planning])][None],
                              pair, models.move_noise, world, learned=learned, exact=exact)
        for signal, values in scored.items():
            # "none of these" is one float a world, the types' likelihoods (n_tau,)
            per_world = (values[0, 0].tolist() if signal.endswith("_none")
                         else list(values[:, 0].T))
            column: list = [None] * len(followed)
            for m, f in enumerate(planning.tolist()):
                column[f] = per_world[m]
            out[signal] = column
    if wants["sightings"].any():
        owner, features, moves = sightings_in(np.stack([obs, next_obs]),
                                              np.stack([log.vision[t, followed],
                                                        log.vision[t + 1, followed]]),
                                              world.predator_speed * world.dt)
        logp = rho.log_probs(features)[:, np.arange(len(moves)), moves].T  # (M, n_tau)
        # The sightings come world by world (`sightings_in`): one slice per world.
        out["sightings"] = np.split(logp, np.searchsorted(owner, np.arange(1, len(followed))))
    return out
