"""Algorithm 2, the paper's online experiment: switching predators, every detector, many runs.

A run is 100 episodes of 100 steps; the predators switch policy every `interval` episodes. For
each interval, all (detector, run) pairs play at once in one `sim.vector`; world layouts depend
on (seed, interval, run, episode) only, so every detector meets the same worlds (common random
numbers) and the same schedule. An episode is then fixed by (run, episode, policy played), so
the detectors of a run that choose the same policy share one played episode: the results are
those of playing every detector's episode separately, at a fraction of the cost. Step-level
detectors (`StepDetector`), which may switch the response at any step, follow the shared
episode of the response they start with and fork it where they switch
(`detection.step_play`). With `switch_steps` the
predators switch every so many steps instead, mid-episode too.

Every detector is also measured step by step (`detection.step_metrics`): the belief it holds
at each step (an episode-level detector's, through the episode) against the true type.
"""

from __future__ import annotations

import gc
from collections.abc import Callable, Sequence
from concurrent.futures import Executor, as_completed
from contextlib import nullcontext
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np
from tqdm import tqdm

from detection.detectors import (
    DETECTORS,
    REFERENCES,
    UNKNOWN,
    Detector,
    StepDetector,
    make_detector,
)
from detection.episode_signals import detector_signals, per_detector, world_signals
from detection.kernels import DetectorBatch
from detection.offline import OfflineContext
from detection.results import ExperimentResults
from detection.rollouts import (
    PlayedEpisodes,
)
from detection.schedule import (
    default_order,
    drawn_schedule,
    order_indices,
    schedule,
    step_schedule,
)
from detection.search import SearchConfig, Searcher, SearchingDetectors, SearchTrace
from detection.shards import Shard, ShardStore, auto_plan, plan
from detection.signal_models import RewardLikelihood, check_reward_likelihood
from detection.signals import SIGNALS
from detection.step_metrics import novelty_summary, run_step_measures, step_summary
from detection.step_play import (
    Followers,
    SharedWorlds,
    StepEpisode,
    WorldSearch,
    first_choices,
    play_shared_episode,
)
from learning.agent import Agent
from learning.infra.cluster import ray_tasks
from learning.infra.processes import torch_threads, worker_pool
from learning.library import Library
from sim.garbage_collection import collect_when_told
from sim.opponents import OPPONENTS
from sim.plugins import load_plugins
from sim.vector import VectorPredatorPrey

_SCHEDULE, _WORLDS = 21, 22  # seed-tree branches


@dataclass(frozen=True)
class ExperimentConfig:
    """What `run_experiment` plays."""

    runs: int = 10
    """Independent runs per (interval, detector); the paper uses 500."""
    intervals: tuple[int, ...] = (4, 8, 10, 12)
    """Episodes between the predators' switches."""
    detectors: tuple[str, ...] = field(default_factory=lambda: tuple(DETECTORS))
    """Detectors and references to compare; default every one registered when the config is
    made."""
    seed: int = 0
    """Root of the schedules' and the world layouts' seeds."""
    episodes: int = 100
    """Episodes per run."""
    order: tuple[str, ...] | None = None
    """Explicit switching order (opponent names, cycled); default: the paper's at interval 10
    for a library of the paper's four types, else a seeded draw per run that never repeats a
    policy twice in a row."""
    reward_likelihood: RewardLikelihood = "split"
    """How the BPR-family detectors' beliefs read u: "split" (caught or not, then a Gaussian of
    u if caught) or "gaussian" (the paper's P); see `OfflineModels.reward_log_likelihood`."""
    plugins: tuple[str, ...] = ()
    """Modules (dotted names or .py files) that register detectors of your own, for every
    worker process to import (`sim.plugins.load_plugins`); import them in this one before the
    config is made, as `bayeslab evaluate --plugin` does, so that their names are known."""
    opponent_plugins: tuple[str, ...] = ()
    """Modules that register predator policies of your own (`sim.opponents.register_opponent`),
    the library's types among them; imported as `plugins` are."""
    switch_steps: int | None = None
    """If set, the predators switch every this many steps, across episode boundaries, instead
    of every `interval` episodes at episode starts; each interval is then one more block of
    runs with seeds of its own."""
    novel: tuple[str, ...] = ()
    """Opponents the library holds no pair for, mixed into the schedules beside its types (a
    seeded draw over all of them, or `order`); a segment of one counts as UNKNOWN: detected
    when the detector flags "none of these" (`Detector.novel`), and a flag raised in a library
    type's episode (or step) is a wrong detection there. Adds the novelty measures
    (`detection.step_metrics.novelty_summary`) to the results."""
    segments: int | None = None
    """If set, a run at interval i holds this many switching segments, segments x i episodes
    (instead of `episodes` at every interval): the reading of the paper's Table 1 under which
    its accumulated rewards grow with the interval (10 segments)."""
    segment_lengths: tuple[int, int] | None = None
    """If set, each segment between the predators' switches lasts a number of episodes drawn
    uniformly from this range, both ends included (a seeded draw per run: OMIS's E = random),
    instead of `intervals`; the runs are then one block, keyed `random LO-HI` and seeded as
    interval HI. Not with `switch_steps` or `segments`."""
    teams: tuple[str, ...] | None = None
    """If set, the opponents the seeded schedules draw from (two or more names of the
    library's types and of `novel`), instead of all of them: the in-context protocol's seen
    and unseen teams at a ratio (`detection.protocol`). Not with `order`."""
    search: SearchConfig | None = None
    """If set, every detector searches before each step (`detection.search`) and plays the
    move its search trusts (an episode-level one in a world of its own)."""

    def to_dict(self) -> dict[str, Any]:
        """The config as results.json and the shards' keys hold it (`search` only when set)."""
        out = asdict(self)
        if self.search is None:
            del out["search"]
        return out

    def episodes_at(self, interval: int) -> int:
        """Episodes per run of the block `interval` (`segments` x interval, or `episodes`)."""
        if self.segments is None or self.switch_steps is not None:
            return self.episodes
        return self.segments * interval

    def __post_init__(self) -> None:
        unknown = [d for d in self.detectors if d not in DETECTORS]
        if unknown:
            raise ValueError(f"unknown detector {unknown[0]!r}; known: {', '.join(DETECTORS)} "
                             "(a plugin's detectors are known once it is loaded: "
                             "sim.plugins.load_plugins)")
        if not self.detectors:
            raise ValueError("no detector to run")
        twice = sorted({d for d in self.detectors if self.detectors.count(d) > 1})
        if twice:
            raise ValueError(f"detector {twice[0]!r} is named twice")
        check_reward_likelihood(self.reward_likelihood)
        if self.runs < 1 or self.episodes < 1:
            raise ValueError("runs and episodes must be at least 1")
        if self.segments is not None and self.segments < 1:
            raise ValueError(f"segments must be at least 1, got {self.segments}")
        if self.segments is not None and self.switch_steps is not None:
            raise ValueError("segments count switching intervals: not with switch_steps")
        if self.segment_lengths is not None and (
                self.switch_steps is not None or self.segments is not None
                or not 1 <= self.segment_lengths[0] <= self.segment_lengths[1]):
            raise ValueError("segment_lengths is (shortest, longest), 1 <= shortest <= longest, "
                             "and is not given with switch_steps or segments")
        if self.switch_steps is not None and self.switch_steps < 1:
            raise ValueError(f"switch_steps must be at least 1, got {self.switch_steps}")
        for interval in self.intervals:
            if interval < 1:
                raise ValueError(f"the switching interval must be at least 1, got {interval}")
        repeated = sorted({i for i in self.intervals if self.intervals.count(i) > 1})
        if repeated:
            raise ValueError(f"interval {repeated[0]} is given twice")
        if self.teams is not None and (len(set(self.teams)) < 2 or self.order is not None):
            raise ValueError("teams names two or more opponents for the schedules to draw "
                             "from, each once, and is not given with an order")


@dataclass
class EpisodeRecord:
    """One episode of the (detector, run) worlds played by episodes, or of the step-level
    worlds (one record each per episode), handed to observers (e.g. a recorder)."""

    interval: int
    episode: int
    detectors: list[str]
    """Detector name of each world."""
    runs: np.ndarray
    """Run index of each world."""
    true_types: np.ndarray
    policies: np.ndarray
    beliefs: np.ndarray
    """(N, n_types) belief after the episode's update."""
    played: PlayedEpisodes
    signals: dict[str, np.ndarray] = field(default_factory=dict)
    step_beliefs: np.ndarray | None = None
    """(N, T, n_types) a step-level detector's belief after every step (None: episode-level
    worlds, whose belief changes between episodes only)."""
    step_policies: np.ndarray | None = None
    """(N, T) the response at every step (step-level worlds)."""
    synced: np.ndarray | None = None
    """(N, T, 3, 5, 2) the synced planning world's predictions, NaN where it made none
    (`detection.step_play.StepEpisode.synced`)."""
    novel: np.ndarray | None = None
    """(N,) each detector's "none of these" flag after the episode (`Detector.novel`); the
    true type of a novel opponent's episode is UNKNOWN."""
    step_novel: np.ndarray | None = None
    """(N, T) the flag after every step (step-level worlds)."""
    search: SearchTrace | None = None
    """What each detector's search gave at every step (`ExperimentConfig.search`)."""

    @classmethod
    def of(cls, interval: int, episode: int, detectors: list[str], runs: np.ndarray,
           true_types: np.ndarray, outcome: EpisodeOutcome) -> EpisodeRecord:
        """The record of an `EpisodeOutcome` (its `played` kept for the observers)."""
        step = outcome.step
        return cls(interval, episode, detectors, runs, true_types, outcome.policies[:, -1],
                   outcome.beliefs, outcome.played, outcome.signals,
                   step_beliefs=None if step is None else step.beliefs,
                   step_policies=None if step is None else step.policies,
                   synced=None if step is None else step.synced, novel=outcome.flagged,
                   step_novel=None if step is None else step.novel,
                   search=outcome.search if step is None else step.search)


Observer = Callable[[EpisodeRecord], None]


def _seed_tree(seed: int, *key: int) -> np.random.SeedSequence:
    return np.random.SeedSequence(seed, spawn_key=key)


def run_interval(
    library: Library,
    config: ExperimentConfig,
    interval: int,
    *,
    observers: Sequence[Observer] = (),
    progress: bool = True,
) -> tuple[dict[str, dict], dict[str, dict], dict[str, dict]]:
    """Every detector's runs at one switching interval (or, with `config.switch_steps`, one
    block of runs whose predators switch every so many steps, seeded by `interval`):
    `summarise(play_runs(...))` of all its runs.

    Returns:
        results[detector] (the episode measures), steps[detector] (`step_summary`) and
        runs[detector] (every measure of every run, in run order: the columns of
        `detection.report.RUN_COLUMNS`, and every episode's reward).
    """
    played = play_runs(library, config, interval, range(config.runs), observers=observers,
                       progress=progress)
    return summarise(library, config, interval, played)


MEASURES = ("rewards", "detected", "right_policy", "detected_steps", "flagged", "flagged_steps")
"""What `play_runs` measures of every (detector, run): arrays (detectors, runs, episodes) and,
for the `_steps` ones, (detectors, runs, episodes, steps)."""


@collect_when_told()  # the worlds are cyclic garbage: see sim.garbage_collection
@torch_threads(1)  # however it is called: see learning.infra.processes.torch_threads
def play_runs(
    library: Library,
    config: ExperimentConfig,
    interval: int,
    runs: range,
    *,
    observers: Sequence[Observer] = (),
    progress: bool = True,
) -> dict[str, np.ndarray]:
    """Play the runs `runs` of every detector at one interval (block); their `MEASURES`.

    Every number of a (detector, run) is a function of the seed, the interval and the run
    alone, whichever other runs are played beside it, in this process or another: the seeds
    of a run's layouts and schedule come from its own index, and every network call pads its
    batch to the rows at which PyTorch's kernels round each row alike
    (`learning.networks.MIN_ROWS`). So blocks of runs played apart and concatenated in run
    order (`merge_runs`) give the arrays of all the runs played at once, bit for bit.
    """
    check_opponents(library, config)
    offline = OfflineContext.of(library)
    run_plan = RunPlan.of(library, config, interval, runs)
    # One world per (detector, run): each detector plays by episodes (the worlds they share)
    # or step by step, following those worlds and forking them where it switches.
    table = _DetectorTable.of(config, offline, len(runs))
    agents = [library[name].agent() for name in library.names]
    measures = _Measures(len(table.detectors), run_plan.types.shape[1], run_plan.types.shape[2])
    label = (f"switching every {interval} steps" if config.switch_steps is not None
             else "segments of {} to {} episodes".format(*config.segment_lengths)
             if config.segment_lengths is not None else f"interval {interval}")
    part = len(runs) < config.runs
    if part:
        label += f", runs {runs.start}-{runs.stop - 1}"
    for e in tqdm(range(run_plan.types.shape[1]), desc=label, disable=not progress,
                  leave=not part):
        outcomes = _play_episode(e, run_plan, table, agents, offline, recorded=bool(observers))
        for rows, outcome in outcomes:
            true = run_plan.truth[table.run_of[rows], e, -1]  # the type that ends the episode
            measures.add(e, rows, outcome, true, run_plan.types[table.run_of[rows], e])
            if observers:
                record = EpisodeRecord.of(interval, e, [table.names[w] for w in rows],
                                          runs.start + table.run_of[rows], true, outcome)
                for observer in observers:
                    observer(record)
                del record
        del outcomes  # this episode's worlds, freed by the next line
        gc.collect()
    return measures.by_detector(len(config.detectors), len(runs))


@dataclass(frozen=True)
class RunPlan:
    """The seeded plan of a block of runs: who plays when, and in which layouts."""

    names: list[str]
    """The library's types, then the opponents it does not hold (`config.novel`)."""
    types: np.ndarray
    """(runs, episodes, steps) the predators' policy (an index into `names`)."""
    truth: np.ndarray
    """The same for the accounting: a novel opponent's segments are UNKNOWN."""
    layout_seeds: np.ndarray
    """(runs, episodes) every episode's layout seed."""

    @classmethod
    def of(cls, library: Library, config: ExperimentConfig, interval: int,
           runs: range) -> RunPlan:
        names = [*library.names, *config.novel]
        steps, n_types = library.world.episode_steps, len(library.names)
        types = _true_types(config, interval, names, steps, runs)
        seeds = np.stack([
            _seed_tree(config.seed, _WORLDS, interval, r).generate_state(
                config.episodes_at(interval), np.uint32) for r in runs]).astype(np.int64)
        return cls(names, types, np.where(types < n_types, types, UNKNOWN), seeds)


@dataclass(frozen=True)
class _DetectorTable:
    """The (detector, run) worlds of a block: world w plays detector `names[w]` in run
    `run_of[w]`, by episodes (`by_episode`) or step by step (`by_step`)."""

    detectors: list[Detector]
    names: list[str]
    run_of: np.ndarray
    by_episode: np.ndarray
    by_step: np.ndarray
    episode_level: DetectorBatch
    step_level: DetectorBatch
    wants: dict[str, np.ndarray]
    """{signal: (len(by_episode),) whether the episode-level detector needs it}."""
    search: SearchingDetectors | None
    """The step-level detectors' search, if the config asks for one."""
    episode_search: SearchingDetectors | None
    """The episode-level detectors' search, if the config asks for one."""

    @classmethod
    def of(cls, config: ExperimentConfig, offline: OfflineContext, runs: int) -> _DetectorTable:
        names = [d for d in config.detectors for _ in range(runs)]
        detectors = [make_detector(d, offline.models, reward_likelihood=config.reward_likelihood)
                     for d in names]
        stepwise = np.array([isinstance(d, StepDetector) for d in detectors], dtype=bool)
        by_episode, by_step = np.flatnonzero(~stepwise), np.flatnonzero(stepwise)
        wants = {s: np.array([s in detectors[w].needs for w in by_episode], dtype=bool)
                 for s in SIGNALS}
        searcher = None if config.search is None else Searcher.of(config.search, offline)
        search = [None if searcher is None or not len(rows) else
                  SearchingDetectors(searcher, [names[w] for w in rows])
                  for rows in (by_step, by_episode)]
        return cls(detectors, names, np.tile(np.arange(runs), len(config.detectors)),
                   by_episode, by_step, DetectorBatch([detectors[w] for w in by_episode]),
                   DetectorBatch([detectors[w] for w in by_step]), wants, *search)


def _play_episode(e: int, run_plan: RunPlan, table: _DetectorTable, agents: Sequence[Agent],
                  offline: OfflineContext, *,
                  recorded: bool) -> list[tuple[np.ndarray, EpisodeOutcome]]:
    """Episode e of every (detector, run) world: the detectors choose, the shared worlds play,
    the detectors update; what each form of detector got (rows of `table`), with what each
    detector played if it is `recorded`."""
    by_episode, by_step = table.by_episode, table.by_step
    run_of, n_types = table.run_of, len(offline.library.names)
    for w in by_episode:  # told the truth: the library's references only
        if type(table.detectors[w]) in REFERENCES:
            table.detectors[w].reveal(int(run_plan.truth[run_of[w], e, -1]))
    through_episode = table.episode_level.beliefs(), table.episode_level.novel()
    policies = table.episode_level.choices()
    first_responses = (first_choices(table.step_level) if len(by_step)
                       else np.zeros(0, np.int64))
    # An episode is a function of (run, episode, policy) alone: the layout, the schedule
    # and the predators' noise come from the run's seeds and the agents are deterministic.
    # So the detectors of a run that choose the same policy share one played episode, the
    # step-level ones until they switch (`detection.step_play`).
    # An episode-level detector that searches plays a world of its own.
    searcher = np.full(len(by_episode) + len(by_step), -1)
    if table.episode_search is not None:
        searcher[:len(by_episode)] = np.arange(len(by_episode))
    keys, world_of = np.unique(np.stack([
        np.concatenate([run_of[by_episode], run_of[by_step]]) * n_types
        + np.concatenate([policies, first_responses]), searcher], axis=1), axis=0,
        return_inverse=True)
    world_of = world_of.reshape(-1)
    ep_world, st_world = world_of[:len(by_episode)], world_of[len(by_episode):]
    world_run, world_policy = keys[:, 0] // n_types, keys[:, 0] % n_types
    world_wants = {s: np.zeros(len(keys), dtype=bool) for s in table.wants}
    for s, rows in table.wants.items():
        np.logical_or.at(world_wants[s], ep_world, rows)
    worlds = SharedWorlds(world_policy, run_plan.layout_seeds[world_run, e].tolist(),
                          run_plan.types[world_run, e], run_plan.names,
                          episode_level=np.bincount(ep_world, minlength=len(keys)) > 0,
                          fork_worlds=np.flatnonzero(world_wants["similarity"]),
                          planned=np.flatnonzero(world_wants["moves"] | world_wants["ideal"]),
                          search=None if table.episode_search is None else WorldSearch(
                              table.episode_search, keys[:, 1],
                              *(held[np.maximum(keys[:, 1], 0)] for held in through_episode)))
    vec = VectorPredatorPrey(len(keys), config=offline.library.world)
    shared = play_shared_episode(vec, agents, worlds,
                                 Followers(table.step_level, st_world, first_responses), offline,
                                 keep_synced=recorded, search=table.search)
    outcomes = []
    if len(by_episode):
        signals = per_detector(world_signals(shared.played, agents, world_policy, world_wants,
                                             worlds.fork_worlds, offline, shared.candidates),
                               ep_world, worlds.fork_worlds, table.wants)
        table.episode_level.update(detector_signals(signals, policies))
        played = (shared.played.select(ep_world, table.wants["similarity"]) if recorded
                  else None)
        outcomes.append((by_episode, EpisodeOutcome.lifted(
            policies, through_episode, table.episode_level, played, signals,
            run_plan.types.shape[2],
            None if shared.search is None else shared.search.select(ep_world))))
    if len(by_step):
        outcomes.append((by_step, EpisodeOutcome.stepped(shared.step, table.step_level)))
    return outcomes


@dataclass(frozen=True)
class EpisodeOutcome:
    """What one episode gave N detectors, the same for both forms. An episode-level detector
    is lifted into the step form (`lifted`): its response, belief and flag hold through the
    episode, and change between episodes only."""

    rewards: np.ndarray
    """(N,) u."""
    policies: np.ndarray
    """(N, T) the response that acted at every step."""
    detected_steps: np.ndarray
    """(N, T) the argmax of the belief held at every step."""
    flagged_steps: np.ndarray
    """(N, T) the "none of these" flag held at every step."""
    beliefs: np.ndarray
    """(N, n_types) the belief after the episode's update."""
    flagged: np.ndarray
    """(N,) the flag after the episode's update."""
    played: PlayedEpisodes | None
    """Each detector's episode (kept for a recording only)."""
    signals: dict[str, np.ndarray]
    step: StepEpisode | None = None
    """The step-level detectors' steps (None for episode-level ones)."""
    search: SearchTrace | None = None
    """What the detectors' searches gave at every step (kept for a recording only)."""

    @classmethod
    def lifted(cls, policies: np.ndarray, through_episode: tuple[np.ndarray, np.ndarray],
             detectors: DetectorBatch, played: PlayedEpisodes | None,
             signals: dict[str, np.ndarray], steps: int,
             search: SearchTrace | None = None) -> EpisodeOutcome:
        """Episode-level detectors that held `through_episode` (beliefs, flags) through the
        episode and have just updated."""
        beliefs, flags = through_episode
        return cls(signals["reward"], np.repeat(policies[:, None], steps, axis=1),
                   np.repeat(beliefs.argmax(axis=1)[:, None], steps, axis=1),
                   np.repeat(flags[:, None], steps, axis=1), detectors.beliefs(),
                   detectors.novel(), played, signals, search=search)

    @classmethod
    def stepped(cls, episode: StepEpisode, detectors: DetectorBatch) -> EpisodeOutcome:
        """Step-level detectors, after the episode's end."""
        return cls(episode.rewards, episode.policies, episode.detected, episode.novel,
                   np.array([d.belief() for d in detectors.detectors]), episode.novel[:, -1],
                   episode.played, {"reward": episode.rewards, "caught": episode.caught},
                   episode)


class _Measures:
    """The `MEASURES` of every world, filled episode by episode."""

    def __init__(self, n: int, episodes: int, steps: int) -> None:
        self.rewards = np.zeros((n, episodes))
        self.detected = np.zeros((n, episodes), dtype=bool)
        self.right_policy = np.zeros((n, episodes))
        self.detected_steps = np.zeros((n, episodes, steps), dtype=np.int8)
        self.flagged = np.zeros((n, episodes), dtype=bool)  # "none of these" after the episode
        self.flagged_steps = np.zeros((n, episodes, steps), dtype=bool)  # ... at each step

    def add(self, e: int, rows: np.ndarray, outcome: EpisodeOutcome, true: np.ndarray,
            types: np.ndarray) -> None:
        """Episode e of the worlds `rows`; `true` (N,) the type that ends it (UNKNOWN for a
        novel opponent: then the flag is the right answer), `types` (N, T) the type at every
        step."""
        self.rewards[rows, e] = outcome.rewards
        self.flagged[rows, e] = outcome.flagged
        self.detected[rows, e] = np.where(true == UNKNOWN, outcome.flagged,
                                          outcome.beliefs.argmax(axis=1) == true)
        self.right_policy[rows, e] = (outcome.policies == types).mean(axis=1)
        self.detected_steps[rows, e] = outcome.detected_steps
        self.flagged_steps[rows, e] = outcome.flagged_steps

    def by_detector(self, detectors: int, runs: int) -> dict[str, np.ndarray]:
        """The measures with their worlds axis split into (detectors, runs)."""
        return {m: getattr(self, m).reshape(detectors, runs, *getattr(self, m).shape[1:])
                for m in MEASURES}


def merge_runs(parts: Sequence[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """The `play_runs` measures of consecutive blocks of runs, as one (in the parts' order)."""
    return {m: np.concatenate([p[m] for p in parts], axis=1) for m in MEASURES}


def merge_shards(played: Sequence[tuple[Shard, dict[str, np.ndarray]]],
                 detectors: Sequence[str]) -> dict[str, np.ndarray]:
    """The measures of all the shards of one block, as one: each detector part's runs in run
    order (`merge_runs`), then the parts' detectors in the order of `detectors`."""
    by_part: dict[tuple[str, ...], list[dict[str, np.ndarray]]] = {}
    for shard, measures in sorted(played, key=lambda item: (item[0].part, item[0].start)):
        by_part.setdefault(shard.detectors or tuple(detectors), []).append(measures)
    merged = [merge_runs(parts) for parts in by_part.values()]
    names = [d for part in by_part for d in part]
    at = [names.index(d) for d in detectors]
    return {m: np.concatenate([part[m] for part in merged])[at] for m in MEASURES}


def detector_parts(detectors: Sequence[str]) -> list[tuple[str, ...]]:
    """The detectors cut in two where the least of their shared work is lost
    (`detection.shards.auto_plan`): those that read the synced planning world (`moves` or
    `ideal`), whose predictions they share, and the others. One part if either is empty."""
    planning = tuple(d for d in detectors if DETECTORS[d].needs & {"moves", "ideal"})
    others = tuple(d for d in detectors if d not in planning)
    return [planning, others] if planning and others else [()]


def summarise(
    library: Library, config: ExperimentConfig, interval: int, played: dict[str, np.ndarray]
) -> tuple[dict[str, dict], dict[str, dict], dict[str, dict]]:
    """`run_interval`'s (results, steps, runs) from the `play_runs` measures of all the runs."""
    names = library.names
    n_types, runs = len(names), config.runs
    steps = library.world.episode_steps
    plan = RunPlan.of(library, config, interval, range(runs))
    types, truth = plan.types, plan.truth
    results, step_results, per_run = {}, {}, {}
    horizon = steps * interval if config.switch_steps is None else config.switch_steps
    true_by_step = truth.reshape(runs, -1)
    known = truth[:, :, -1] != UNKNOWN  # the episodes that end with a library type
    for i, d in enumerate(config.detectors):
        rewards, detected = played["rewards"][i], played["detected"][i]
        right_policy, flagged = played["right_policy"][i], played["flagged"][i]
        flagged_steps = played["flagged_steps"][i].reshape(runs, -1)
        # With novel opponents in play a flag is the answer "none of these": right in their
        # segments, wrong in a library type's (else a detector that always flags loses
        # nothing). Without them no flag is scored.
        if config.novel:
            detected = detected & ~(flagged & (truth[:, :, -1] != UNKNOWN))
        scored = flagged_steps if config.novel else np.zeros_like(flagged_steps)
        detected_by_step = np.where(scored, UNKNOWN, played["detected_steps"][i].reshape(runs, -1))
        accumulated = rewards.sum(axis=1)
        accuracy = detected.mean(axis=1)
        results[d] = {
            "accumulated_reward": {"mean": float(accumulated.mean()),
                                   "std": float(accumulated.std())},
            "detection_accuracy": {"mean": float(accuracy.mean()), "std": float(accuracy.std())},
            "response_accuracy": {"mean": float(right_policy.mean(axis=1).mean()),
                                  "std": float(right_policy.mean(axis=1).std())},
            "episodic_reward": rewards.mean(axis=0).tolist(),
            "episodic_detection": detected.mean(axis=0).tolist(),
        }
        if config.novel:
            results[d]["novelty"] = novelty_summary(
                flagged, types[:, :, -1], flagged_steps, types.reshape(runs, -1), n_types,
                step_level=issubclass(DETECTORS[d], StepDetector))
        step_results[d] = step_summary(detected_by_step, true_by_step, horizon)
        per_run[d] = {"accumulated_reward": accumulated.tolist(),
                      "detection_accuracy": accuracy.tolist(),
                      "seen_detection_accuracy": [
                          float(detected[r][known[r]].mean()) if known[r].any() else None
                          for r in range(runs)],
                      "response_accuracy": right_policy.mean(axis=1).tolist(),
                      **run_step_measures(detected_by_step, true_by_step),
                      "episodic_reward": rewards.tolist()}  # (runs, episodes)
    return results, step_results, per_run


def _true_types(config: ExperimentConfig, interval: int, names: Sequence[str],
                steps: int, runs: range) -> np.ndarray:
    """(runs, episodes, steps) the predators' policy (index into `names`) at every step of
    the runs `runs`."""
    out = []
    n_types = len(names)
    teams = None if config.teams is None else order_indices(config.teams, names)
    order = (order_indices(config.order, names) if config.order is not None
             else None if config.switch_steps is not None or teams is not None
             else default_order(interval, names))
    for r in runs:
        rng = np.random.default_rng(_seed_tree(config.seed, _SCHEDULE, interval, r))
        if config.segment_lengths is not None:
            by_episode = drawn_schedule(config.episodes, config.segment_lengths, n_types, rng,
                                        order, teams)
            out.append(np.repeat(by_episode[:, None], steps, axis=1))
        elif config.switch_steps is None:
            by_episode = schedule(config.episodes_at(interval), interval, n_types, rng, order,
                                  teams)
            out.append(np.repeat(by_episode[:, None], steps, axis=1))
        else:
            out.append(step_schedule(config.episodes, steps, config.switch_steps, n_types, rng,
                                     order, teams))
    return np.stack(out)


def check_opponents(library: Library, config: ExperimentConfig) -> None:
    """Refuse, in one line, an experiment its library cannot play: fewer than two types, a type
    whose policy is not registered (its plugin not loaded), or an order naming an opponent the
    library has no pair for.

    Raises:
        ValueError: what is wrong, and how to mend it.
    """
    names = library.names
    if len(names) < 2:
        raise ValueError(f"the library holds {len(names)} type(s) ({', '.join(names)}); "
                         "detection needs two or more")
    unknown = [name for name in (*names, *config.novel) if name not in OPPONENTS]
    if unknown:
        raise ValueError(f"opponent {unknown[0]!r} is not a registered opponent policy; load "
                         "the module that registers it with --opponent-plugin")
    known = [name for name in config.novel if name in names]
    if known:
        raise ValueError(f"--novel {known[0]!r}: the library holds a pair for it (a novel "
                         "opponent is one it has never met)")
    if config.order is not None:
        order_indices(config.order, [*names, *config.novel])
    if config.teams is not None:
        order_indices(config.teams, [*names, *config.novel])


def _shard_worker(library: Library, config: ExperimentConfig, shard: Shard
                  ) -> dict[str, np.ndarray]:
    # A spawned process, or a Ray worker, starts with the built-in detectors and opponents only.
    load_plugins((*config.opponent_plugins, *config.plugins))
    return play_shard(library, config, shard, progress=False)


def play_shard(library: Library, config: ExperimentConfig, shard: Shard, *,
               observers: Sequence[Observer] = (), progress: bool = True
               ) -> dict[str, np.ndarray]:
    """`play_runs` of the shard's runs and detectors."""
    part = replace(config, detectors=shard.detectors) if shard.detectors else config
    return play_runs(library, part, shard.interval, shard.runs, observers=observers,
                     progress=progress)


def shard_plan(config: ExperimentConfig, workers: int, shard_runs: int | None = None, *,
               recording: bool = False) -> tuple[int, list[tuple[str, ...]]]:
    """(runs per shard, detector parts) of `run_experiment`: `shard_runs` of all the
    detectors if given, every block whole for a recording, else `auto_plan` for `workers`."""
    if recording:
        return config.runs, [()]
    if shard_runs is not None:
        return shard_runs, [()]
    return auto_plan(config.runs, len(blocks(config)), workers, detector_parts(config.detectors))


def blocks(config: ExperimentConfig) -> list[tuple[str, int]]:
    """(results key, the `interval` argument of `run_interval`) of every block of runs: the
    intervals, the one block "K steps" when the predators switch every K steps, or the one
    block "random LO-HI" of drawn segment lengths (seeded as interval HI)."""
    if config.switch_steps is not None:
        return [(f"{config.switch_steps} steps", config.switch_steps)]
    if config.segment_lengths is not None:
        shortest, longest = config.segment_lengths
        return [(f"random {shortest}-{longest}", longest)]
    return [(str(i), i) for i in config.intervals]


def run_experiment(
    library: Library,
    config: ExperimentConfig,
    *,
    observers: Sequence[Observer] = (),
    progress: bool = True,
    workers: int = 1,
    shard_runs: int | None = None,
    store: ShardStore | None = None,
    ray: str | None = None,
    pool: Executor | None = None,
) -> ExperimentResults:
    """All blocks (`blocks`): every detector's episode, step and per-run measures
    (`ExperimentResults`, whose `to_json()` is results.json).

    The work is cut into shards of `shard_runs` runs of a block (`detection.shards`; by
    default `shard_plan` for `workers`, which may also cut a block's detectors), played
    in this process (`workers=1`), in `workers` local processes, or as Ray tasks (`ray`: a
    cluster's address, or "" for a local Ray instance of `workers` CPUs); every way gives the
    same results, bit for bit (`play_runs`). A `pool` of `workers` processes (the caller's
    `learning.infra.processes.worker_pool`, to use it after) serves instead of one made here. With
    a `store`, the shards it holds for this config and library are reused and every shard
    played is saved into it as it finishes, so that a killed run resumes. Observers
    (recording) need this process: each block is then played as one shard, and the store is
    not read.
    """
    if (workers > 1 or ray is not None) and observers:
        raise ValueError("observers (recording) need workers=1 and no Ray")
    check_opponents(library, config)
    keys = blocks(config)
    if observers:
        store = None
    shards = plan(keys, config.runs, *shard_plan(config, workers, shard_runs,
                                                 recording=bool(observers)))
    done = {} if store is None else {s: m for s in shards if (m := store.load(s)) is not None}
    todo = [s for s in shards if s not in done]
    summaries: dict[str, tuple[dict, dict, dict]] = {}
    bar = tqdm(total=len(shards), initial=len(done), desc="shards", unit="shard",
               disable=not progress or len(shards) == 1)

    def summarise_ready() -> None:  # a block whose shards are all in, its measures then freed
        for key, interval in keys:
            mine = [s for s in shards if s.key == key]
            if key not in summaries and all(s in done for s in mine):
                summaries[key] = summarise(library, config, interval, merge_shards(
                    [(s, done.pop(s)) for s in mine], config.detectors))

    def finished(shard: Shard, measures: dict[str, np.ndarray]) -> None:
        if store is not None:
            store.save(shard, measures)
        done[shard] = measures
        bar.update()
        summarise_ready()

    summarise_ready()  # blocks wholly reused
    with bar:
        if ray is not None:
            for i, measures in ray_tasks(_shard_worker, library, [(config, s) for s in todo],
                                         address=ray, cpus=workers):
                finished(todo[i], measures)
        elif workers <= 1:
            for s in todo:
                finished(s, play_shard(library, config, s, observers=observers,
                                       progress=progress))
        else:
            with nullcontext(pool) if pool is not None else worker_pool(workers) as processes:
                futures = {processes.submit(_shard_worker, library, config, s): s for s in todo}
                for future in as_completed(futures):
                    finished(futures[future], future.result())
    results, steps, runs = ({key: summaries[key][k] for key, _ in keys} for k in range(3))
    return ExperimentResults(config.to_dict(), library.names, results, steps, runs)
