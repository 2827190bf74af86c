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

from detection.kernels import DetectorBatch, StepColumns
from detection.offline import OfflineContext
from detection.planning import SyncedPlanner, move_densities, scored_under
from detection.rollouts import EpisodeLog, PlayedEpisodes, play_episodes, sightings_in
from detection.search import (
    Rollouts,
    SearchingDetectors,
    SearchTrace,
    searched_actions,
)
from detection.signals import STEP_SIGNALS, EpisodeSignals
from learning.agent import Agent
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
    search: SearchTrace | None = None
    """What each detector's search gave at every step (with `keep_synced` and a search)."""


@dataclass(frozen=True)
class SharedEpisode:
    """One episode of K shared worlds and of the step-level detectors that followed them."""

    played: PlayedEpisodes
    """The K shared worlds' episodes (with the fork of their start, if asked for)."""
    candidates: np.ndarray | None
    """(T, M, 3, 5, 2) the synced planning world's predictions (`SyncedPlanner.predict`) of
    the shared worlds `planned` at every step (None without step-level detectors)."""
    step: StepEpisode | None
    """What the step-level detectors did (None without them)."""
    search: SearchTrace | None = None
    """(K worlds) what the searches of the episode-level detectors gave at every step, in the
    worlds they search alone (with `keep_synced`; NaN elsewhere)."""


def first_choices(detectors: DetectorBatch) -> np.ndarray:
    """(N,) the response each step-level detector starts the episode with: `choose` (its
    episode-level choice, which starts its episode), then the first step's `choose_step`."""
    detectors.choices()
    return detectors.choices(per_step=True)


@dataclass(frozen=True)
class SharedWorlds:
    """The K worlds of one episode: one per (run, response) that some detector of the run
    starts the episode with."""

    policies: np.ndarray
    """(K,) the response each world starts with (an `agents` index)."""
    seeds: list[int]
    """(K,) the worlds' layout seeds."""
    types: np.ndarray
    """(K, T) the predators' policy (index into `names`) at every step."""
    names: Sequence[str]
    """The opponents `types` index: the library's types, then any it does not hold."""
    episode_level: np.ndarray
    """(K,) the worlds that episode-level detectors play: their response never changes."""
    fork_worlds: np.ndarray
    """The worlds also forked at the start (env_p, as `play_episodes`)."""
    planned: np.ndarray
    """The worlds whose synced planning the episode-level detectors read (`candidates`)."""
    search: WorldSearch | None = None
    """The episode-level detectors that search, each in a world of its own."""


@dataclass(frozen=True)
class WorldSearch:
    """The episode-level detectors that search (`detection.search`), each alone in one of the
    K shared worlds, through one episode: their belief and flag hold through it."""

    search: SearchingDetectors
    """The search of the block's episode-level detectors."""
    detectors: np.ndarray
    """(K,) the episode-level detector that searches in each world (-1: none)."""
    beliefs: np.ndarray
    """(K, n_types) its belief through the episode (rows of worlds without one unread)."""
    novel: np.ndarray
    """(K,) its "none of these" flag through the episode."""


@dataclass(frozen=True)
class Followers:
    """The N step-level detectors of an episode and where each starts (`first_choices`)."""

    detectors: DetectorBatch
    starts: np.ndarray
    """(N,) the world each starts in."""
    first_responses: np.ndarray
    """(N,) its first choice: the response of that world."""


def play_shared_episode(vec: VectorPredatorPrey, agents: Sequence[Agent], worlds: SharedWorlds,
                        followers: Followers, offline: OfflineContext, *,
                        keep_synced: bool = False,
                        search: SearchingDetectors | None = None) -> SharedEpisode:
    """Play one episode in the K worlds of `vec` (reset here) and in the forks the step-level
    detectors take; update each step-level detector at every step and at the end. Without
    step-level detectors the worlds play as `play_episodes` plays them.

    `agents` holds one agent per library policy; `keep_synced` keeps the synced planning
    world's predictions (for a recording). With `search`, each step-level detector plays the
    move its search trusts (`detection.search`), forking its world where that move is not the
    world's; with `worlds.search`, so do the episode-level detectors that search, each in a
    world of its own.
    """
    if not len(followers.detectors) and worlds.search is None:
        return SharedEpisode(_played_alone(vec, agents, worlds), None, None)
    k, steps = worlds.types.shape
    n = len(followers.detectors)
    obs, info = vec.reset(seed=list(worlds.seeds),
                          options={"opponent": [worlds.names[x] for x in worlds.types[:, 0]]})
    start = vec.fork(worlds.fork_worlds) if len(worlds.fork_worlds) else None
    # A fork adds a world that step-level detectors play and empties none: k + n worlds at
    # most. The means of the worlds that keep their response are kept for their
    # reconstructions, as `play_episodes` keeps them.
    log = EpisodeLog(vec, obs, info["vision"], capacity=k + n,
                     latent_dim=agents[0].model.config.latent_dim)
    log.means_of[:k][worlds.episode_level] = worlds.policies[worlds.episode_level]
    rows = _Rows(vec, worlds, followers.starts, len(agents))
    for agent in agents:  # every agent may act in every world, row i of the log
        agent.reset(k)
    need = {s: np.array([s in d.needs for d in followers.detectors.detectors], dtype=bool)
            for s in STEP_SIGNALS}
    plans = need["moves"] | need["ideal"]
    searching = search is not None or worlds.search is not None
    planner = (SyncedPlanner(offline.library.world, obs)
               if plans.any() or len(worlds.planned) or searching else None)
    looking = (_EpisodeSearch(search, followers.detectors, rows, planner, worlds, log,
                              keep=keep_synced) if searching else None)
    trace = StepTrace(n, steps, len(offline.library.names), keep_synced)
    ep_candidates = np.full((steps, len(worlds.planned), 3, 5, 2), np.nan)
    for t in range(steps):
        choice = followers.first_responses if t == 0 else followers.detectors.choices(per_step=True)
        trace.policies[:, t] = choice
        rows.follow(choice, t, log, agents)
        actions = rows.act(agents, log, t)
        if looking is not None:
            actions = looking.act(t, actions, agents)
        rows.step(log, t)
        # The synced planning world, once per world: the followed worlds whose detectors plan,
        # the shared worlds the episode-level detectors score, and those of imitating searches.
        imitating = [] if looking is None else looking.imitating()
        plan_rows = np.union1d(rows.of[plans], worlds.planned)
        for _, _, row_of in imitating:
            plan_rows = np.union1d(plan_rows, row_of)
        plan_rows = plan_rows.astype(np.int64)
        candidates = np.full((len(plan_rows), 3, 5, 2), np.nan)
        if planner is not None:
            candidates = planner.predict(log.obs[t, plan_rows], actions[plan_rows],
                                         log.obs[t + 1, plan_rows], worlds=rows.root[plan_rows])
            ep_candidates[t] = candidates[np.searchsorted(plan_rows, worlds.planned)]
            if imitating:
                looking.observe(imitating, plan_rows, candidates, t)
        if n:
            _update_followers(followers.detectors, rows.of, need, (plan_rows, candidates), log,
                              t, offline, trace)
        if trace.synced is not None:
            trace.synced[plans, t] = candidates[np.searchsorted(plan_rows, rows.of[plans])]
    played = log.played(count=rows.count)
    u, caught = played.episodic_rewards, played.caught
    for w, d in enumerate(followers.detectors.detectors):
        d.update(EpisodeSignals(policy=int(trace.policies[w, -1]), reward=float(u[rows.of[w]]),
                                caught=bool(caught[rows.of[w]])))
    shared = log.played(start, np.asarray(worlds.fork_worlds, dtype=np.int64), count=k)
    mine = StepEpisode(u[rows.of], trace.beliefs.argmax(axis=2), trace.policies, trace.beliefs,
                       caught[rows.of], played.select(rows.of), trace.synced, trace.novel,
                       None if looking is None else looking.kept_steps)
    return SharedEpisode(shared, ep_candidates, mine, None if looking is None else looking.kept)


def _played_alone(vec: VectorPredatorPrey, agents: Sequence[Agent],
                  worlds: SharedWorlds) -> PlayedEpisodes:
    """The K worlds' episode when no step-level detector follows them (`play_episodes`)."""
    types, names = worlds.types, worlds.names
    switching = (types != types[:, :1]).any()
    return play_episodes(vec, agents, worlds.policies, worlds.seeds,
                         [names[x] for x in types[:, 0]], fork_worlds=worlds.fork_worlds,
                         step_opponents=([[names[x] for x in row] for row in types]
                                         if switching else None))


class StepTrace:
    """What the step-level detectors did at every step of an episode, detector-major."""

    def __init__(self, n: int, steps: int, n_types: int, keep_synced: bool) -> None:
        self.policies = np.zeros((n, steps), dtype=np.int64)
        self.beliefs = np.empty((n, steps, n_types))
        self.novel = np.zeros((n, steps), dtype=bool)
        self.synced = np.full((n, steps, 3, 5, 2), np.nan) if keep_synced else None


def _update_followers(detectors: DetectorBatch, row_of: np.ndarray,
                      need: dict[str, np.ndarray], plan: tuple[np.ndarray, np.ndarray],
                      log: EpisodeLog, t: int, offline: OfflineContext,
                      trace: StepTrace) -> None:
    """Step t's signals, computed once per followed world, to every step-level detector in it
    (only those it needs); their beliefs and flags into `trace`."""
    followed = np.unique(row_of)
    at = np.searchsorted(followed, row_of)
    wants = {s: np.zeros(len(followed), dtype=bool) for s in need}
    for s, needing in need.items():
        np.logical_or.at(wants[s], at, needing)
    values, given, sightings_at = _step_signals(t, followed, wants, plan, log, offline)
    detectors.update_step(StepColumns(t, trace.policies[:, t], log.rewards[t, row_of], values,
                                      given, at, sightings_at))
    trace.beliefs[:, t] = detectors.beliefs()
    trace.novel[:, t] = detectors.novel()


class _Rows:
    """The worlds of an episode as rows of its log: the K shared ones (`vec`), then the forks
    the step-level detectors take, in the order taken (`forked`, row k + j its world j)."""

    def __init__(self, vec: VectorPredatorPrey, worlds: SharedWorlds, starts: np.ndarray,
                 n_agents: int) -> None:
        k, n = len(worlds.policies), len(starts)
        self.vec, self.forked, self.k, self.count = vec, None, k, k
        self.types, self.names = worlds.types, worlds.names
        self.policy = np.concatenate([worlds.policies, np.zeros(n, dtype=np.int64)])
        # The shared world each row descends from: its run's predators and obstacles.
        self.root = np.concatenate([np.arange(k), np.zeros(n, dtype=np.int64)])
        # A world an episode-level detector plays keeps its response; a fork has none.
        self.keeps_response = np.concatenate([worlds.episode_level, np.zeros(n, dtype=bool)])
        self.of = np.asarray(starts, dtype=np.int64).copy()
        """(N,) the row each step-level detector is in."""
        self.read = np.zeros((n_agents, k + n), dtype=np.int64)
        """read[j, i]: the step whose observation agent j's memory of row i reads next."""

    def follow(self, choice: np.ndarray, t: int, log: EpisodeLog,
               agents: Sequence[Agent]) -> None:
        """Detectors whose choice is not their world's response leave it for a fork, taken
        before step t (`_regroup`)."""
        forks = self._regroup(self.policy, choice)
        for _, new, q in forks:
            self.policy[new] = q
        self._take(forks, t, log, agents)

    def divert(self, wanted: np.ndarray, actions: np.ndarray, t: int, log: EpisodeLog,
               agents: Sequence[Agent]) -> np.ndarray:
        """Step t's actions (`actions` (rows,) extended) once the detectors play the moves
        they want (`wanted` (N,), a search's): those whose move is not their world's leave it
        for a fork, taken before step t (`_regroup`), that keeps the world's response."""
        moves = np.concatenate([actions, np.zeros(len(self.of), dtype=np.int64)])
        forks = self._regroup(moves, wanted)
        for row, new, q in forks:
            self.policy[new], moves[new] = self.policy[row], q
        self._take(forks, t, log, agents)
        log.actions[t, :self.count] = moves[:self.count]
        return moves[:self.count]

    def _regroup(self, held: np.ndarray, wanted: np.ndarray) -> list[tuple[int, int, int]]:
        """The detectors whose `wanted` (N,) value (a response, a move) is not the `held` one
        of their row move to new rows: detectors in one row that want alike stay together, and
        a row no episode-level detector plays takes one of its detectors' values in place
        (`held` updated). (source row, new row, its value) of each new row."""
        forks: list[tuple[int, int, int]] = []
        for row in np.unique(self.of[wanted != held[self.of]]).tolist():
            members = np.flatnonzero(self.of == row)
            asked = wanted[members]
            if not self.keeps_response[row] and not (asked == held[row]).any():
                held[row] = asked[0]  # one of them takes the world over
            for q in np.unique(asked[asked != held[row]]).tolist():
                self.of[members[asked == q]] = self.count
                self.root[self.count] = self.root[row]
                forks.append((row, self.count, q))
                self.count += 1
        return forks

    def _take(self, forks: list[tuple[int, int, int]], t: int, log: EpisodeLog,
              agents: Sequence[Agent]) -> None:
        """Take the forks (source row, new row, its value) before step t: the log's rows,
        every agent's memory and the worlds."""
        if not forks:
            return
        sources = np.array([s for s, _, _ in forks])
        new = np.array([r for _, r, _ in forks])
        log.fork(sources, new, t)
        for agent in agents:
            agent.fork(sources)
        self.read[:, new] = self.read[:, sources]
        for is_fork, run in groupby(sources.tolist(), key=lambda r: r >= self.k):
            origin = self.forked if is_fork else self.vec
            local = [r - self.k if is_fork else r for r in run]
            if self.forked is None:
                self.forked = origin.fork(local)
            else:
                self.forked.append_forks(origin, local)

    def act(self, agents: Sequence[Agent], log: EpisodeLog, t: int) -> np.ndarray:
        """Step t's prey actions in every row, by the agent of its response (into `log`)."""
        actions = np.empty(self.count, dtype=np.int64)
        for j, agent in enumerate(agents):
            mine = np.flatnonzero(self.policy[:self.count] == j)
            if len(mine):
                actions[mine] = _act_in(agent, self.read[j], mine, log, t)
                log.means[t, mine] = agent.latest_mean
        log.actions[t, :self.count] = actions
        return actions

    def step(self, log: EpisodeLog, t: int) -> None:
        """Step every world, its predators switched first where their type changes at t."""
        for part, part_rows in ((self.vec, np.arange(self.k)),
                                (self.forked, np.arange(self.k, self.count))):
            if part is None:
                continue
            now = self.types[self.root[part_rows], t]
            if t and (now != self.types[self.root[part_rows], t - 1]).any():
                part.switch_opponents([self.names[x] for x in now])
            log.step(part, t, part_rows)


class _EpisodeSearch:
    """The searches of one episode (`detection.search`): the step-level detectors' (`search`)
    and those of the episode-level detectors that search in a world of their own
    (`worlds.search`). Each search runs in its row's planning world from its prey's o_t,
    with the row's response and the latent that response's agent holds there."""

    def __init__(self, search: SearchingDetectors | None, detectors: DetectorBatch,
                 rows: _Rows, planner: SyncedPlanner, worlds: SharedWorlds,
                 log: EpisodeLog, *, keep: bool = False) -> None:
        self.search, self.detectors, self.rows = search, detectors, rows
        self.planner, self.worlds, self.log = planner, worlds, log
        self.shared = (np.zeros(0, np.int64) if worlds.search is None
                       else np.flatnonzero(worlds.search.detectors >= 0))
        """The shared worlds whose episode-level detector searches."""
        steps = worlds.types.shape[1]
        self.kept = (SearchTrace.empty(len(worlds.policies), steps,
                                       worlds.search.search.searcher.config)
                     if keep and len(self.shared) else None)
        """What their searches gave at every step (K worlds), kept for a recording."""
        self.kept_steps = (SearchTrace.empty(len(detectors), steps, search.searcher.config)
                           if keep and search is not None else None)
        """What the step-level detectors' searches gave at every step, kept likewise."""

    def act(self, t: int, actions: np.ndarray, agents: Sequence[Agent]) -> np.ndarray:
        """Step t's actions once every searching detector plays the move its search trusts:
        in place in its own world (episode-level), or in a fork of its world where that move
        is not the world's (step-level)."""
        held = self.worlds.search
        if held is not None and len(self.shared):
            which = held.detectors[self.shared]
            teams = held.search.teams(which, held.beliefs[self.shared], held.novel[self.shared])
            rolled, wanted = self._rollouts(held.search, which, self.shared, teams, t, actions)
            if self.kept is not None:
                _keep(self.kept, self.shared, t, rolled, wanted != actions[self.shared])
            actions[self.shared] = self.log.actions[t, self.shared] = wanted
        if self.search is None:
            return actions
        which = np.arange(len(self.detectors))
        teams = self.search.teams(which, self.detectors.beliefs(), self.detectors.novel())
        rolled, wanted = self._rollouts(self.search, which, self.rows.of, teams, t, actions)
        if self.kept_steps is not None:
            _keep(self.kept_steps, which, t, rolled, wanted != actions[self.rows.of])
        return self.rows.divert(wanted, actions, t, self.log, agents)

    def _rollouts(self, search: SearchingDetectors, which: np.ndarray, row_of: np.ndarray,
                  teams: list, t: int, actions: np.ndarray) -> tuple[Rollouts, np.ndarray]:
        """The searches of the detectors `which` in the rows `row_of` under their `teams`, and
        the moves they trust."""
        roots = self.rows.root[row_of]
        rolled = search.searcher.values(
            [self.planner.worlds[r] for r in roots.tolist()], self.log.obs[t, row_of],
            self.rows.policy[row_of], self.log.means[t, row_of], teams,
            search.seeds(which, np.asarray(self.worlds.seeds)[roots], t))
        return rolled, searched_actions(rolled.values, actions[row_of],
                                        search.searcher.config.margin)

    def imitating(self) -> list[tuple[SearchingDetectors, np.ndarray, np.ndarray]]:
        """(search, detectors, their rows) of the detectors whose search moves the predators
        by an imitator now."""
        out = []
        if self.search is not None:
            followers = np.flatnonzero(self.search.imitating(np.arange(len(self.detectors))))
            out.append((self.search, followers, self.rows.of[followers]))
        held = self.worlds.search
        if held is not None and len(self.shared):
            flagged = self.shared[held.search.imitating(held.detectors[self.shared])]
            out.append((held.search, held.detectors[flagged], flagged))
        return [entry for entry in out if len(entry[1])]

    def observe(self, imitating: list, plan_rows: np.ndarray, candidates: np.ndarray,
                t: int) -> None:
        """Count step t's seen moves into the imitators of `imitating` (`imitating()`), from
        the synced planning world's predictions of `plan_rows`."""
        log = self.log
        for search, which, row_of in imitating:
            search.observe(which, log.obs[t, row_of], log.obs[t + 1, row_of],
                           candidates[np.searchsorted(plan_rows, row_of)], self.rows.vec.config)


def _keep(kept: SearchTrace, rows: np.ndarray, t: int, rolled: Rollouts,
          trusted: np.ndarray) -> None:
    """Step t's searches of the trace's `rows` into `kept`."""
    kept.values[rows, t], kept.paths[rows, t], kept.trusted[rows, t] = (
        rolled.values, rolled.paths, trusted)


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


def _step_signals(t: int, followed: np.ndarray, wants: dict[str, np.ndarray],
                  plan: tuple[np.ndarray, np.ndarray], log: EpisodeLog,
                  offline: OfflineContext) -> tuple[dict, dict, np.ndarray | None]:
    """Step t's signals of the worlds `followed` that some detector in them `wants`: the
    `StepColumns`' `values`, `given` and `sightings_at`; `plan` is (plan_rows, candidates): the
    planning world's predictions of the worlds `plan_rows`."""
    world, models = offline.library.world, offline.models
    plan_rows, candidates = plan
    obs, next_obs = log.obs[t, followed], log.obs[t + 1, followed]
    count = len(followed)
    values: dict[str, np.ndarray] = {}
    given = {s: np.zeros(count, dtype=bool) for s in STEP_SIGNALS}
    planning = np.flatnonzero(wants["moves"] | wants["ideal"])
    if len(planning):
        densities = move_densities(
            candidates[np.searchsorted(plan_rows, followed[planning])][None],
            np.stack([obs[planning], next_obs[planning]]), models.move_noise, world)
        for signal in ("moves", "ideal"):
            rows = np.flatnonzero(wants[signal][planning])  # each signal where it is wanted
            if not len(rows):
                continue
            mine = densities.of_worlds(rows)
            probs, floor = offline.move_models_of(signal, obs[planning[rows]], mine.seen[0])
            for name, scores in scored_under(mine, probs[:, None], signal, floor=floor).items():
                # "none of these" is one float a world, the types' likelihoods (n_tau,)
                per_world = scores[0, 0] if name.endswith("_none") else scores[:, 0].T
                values[name] = np.full((count, *per_world.shape[1:]), np.nan)
                values[name][planning[rows]] = per_world
            given[signal][planning[rows]] = True
    at = None
    asking = np.flatnonzero(wants["sightings"])
    if len(asking):
        owner, features, moves = sightings_in(np.stack([obs[asking], next_obs[asking]]),
                                              np.stack([log.vision[t, followed[asking]],
                                                        log.vision[t + 1, followed[asking]]]),
                                              world.predator_speed * world.dt)
        # (M, n_tau) log rho_tau(a | o) of every sighting, world by world (`sightings_in`)
        values["sightings"] = offline.sightings.log_probs(features)[:, np.arange(len(moves)),
                                                                     moves].T
        at = np.searchsorted(asking[owner], np.arange(count + 1))
        given["sightings"][asking] = True
    return values, given, at
