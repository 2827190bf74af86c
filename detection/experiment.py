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
import math
from collections.abc import Callable, Sequence
from concurrent.futures import Executor, as_completed
from contextlib import nullcontext
from dataclasses import asdict, dataclass, field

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
from detection.ideal import move_probabilities
from detection.kernels import DetectorBatch
from detection.offline import load_offline
from detection.planning import candidate_moves, scored_moves, seen_moves
from detection.results import ExperimentResults
from detection.rollouts import (
    PlayedEpisodes,
    planning_similarity,
    play_episodes,
    reconstruction_accuracy,
    reconstructions,
    sightings,
)
from detection.schedule import default_order, order_indices, schedule, step_schedule
from detection.shards import Shard, ShardStore, auto_shard_runs, plan
from detection.sighting_networks import SightingModels
from detection.signal_models import OfflineModels, RewardLikelihood, check_reward_likelihood
from detection.signals import SIGNALS, EpisodeSignals, MoveEvidence
from detection.step_metrics import novelty_summary, run_step_measures, step_summary
from detection.step_play import first_choices, play_shared_episode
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
        if self.switch_steps is not None and self.switch_steps < 1:
            raise ValueError(f"switch_steps must be at least 1, got {self.switch_steps}")
        for interval in self.intervals:
            if interval < 1:
                raise ValueError(f"the switching interval must be at least 1, got {interval}")
        repeated = sorted({i for i in self.intervals if self.intervals.count(i) > 1})
        if repeated:
            raise ValueError(f"interval {repeated[0]} is given twice")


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


Observer = Callable[[EpisodeRecord], None]


def _seed_tree(seed: int, *key: int) -> np.random.SeedSequence:
    return np.random.SeedSequence(seed, spawn_key=key)


@collect_when_told()  # the worlds are cyclic garbage: see sim.garbage_collection
@torch_threads(1)  # however it is called: see learning.infra.processes.torch_threads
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
    models, rho = load_offline(library)
    names = library.names
    n_types, episodes = len(names), config.episodes_at(interval)
    steps = library.world.episode_steps
    played_names = [*names, *config.novel]  # the types, then the opponents they do not hold
    types = _true_types(config, interval, played_names, steps, runs)  # (runs, episodes, steps)
    # The accounting's types: a novel opponent's segments are UNKNOWN.
    truth = np.where(types < n_types, types, UNKNOWN)
    layout_seeds = np.stack([
        _seed_tree(config.seed, _WORLDS, interval, r).generate_state(episodes, np.uint32)
        for r in runs]).astype(np.int64)

    worlds = [(d, r) for d in config.detectors for r in range(len(runs))]
    detector_of = [d for d, _ in worlds]
    run_of = np.array([r for _, r in worlds])  # index into `runs`
    detectors: list[Detector] = [make_detector(d, models,
                                               reward_likelihood=config.reward_likelihood)
                                 for d in detector_of]
    stepwise = np.array([isinstance(d, StepDetector) for d in detectors], dtype=bool)
    ep = np.flatnonzero(~stepwise)  # played by episodes, shared between detectors
    st = np.flatnonzero(stepwise)  # played step by step, forking the shared worlds to switch
    ep_detectors = DetectorBatch([detectors[w] for w in ep])
    st_detectors = DetectorBatch([detectors[w] for w in st])
    ep_detector_of = [detector_of[w] for w in ep]
    ep_run_of = run_of[ep]
    needs = np.array([sorted(DETECTORS[d].needs) for d in ep_detector_of], dtype=object)
    wants = {s: np.array([s in n for n in needs], dtype=bool) for s in SIGNALS}
    agents = [library[name].agent() for name in names]
    n = len(worlds)
    rewards = np.zeros((n, episodes))
    detected = np.zeros((n, episodes), dtype=bool)
    right_policy = np.zeros((n, episodes))
    detected_steps = np.zeros((n, episodes, steps), dtype=np.int8)  # belief argmax at each step
    flagged = np.zeros((n, episodes), dtype=bool)  # "none of these" after the episode
    flagged_steps = np.zeros((n, episodes, steps), dtype=bool)  # ... at each step

    label = (f"interval {interval}" if config.switch_steps is None
             else f"switching every {interval} steps")
    part = len(runs) < config.runs
    if part:
        label += f", runs {runs.start}-{runs.stop - 1}"
    bar = tqdm(range(episodes), desc=label, disable=not progress, leave=not part)
    for e in bar:
        true = truth[run_of, e, -1]  # the type that ends the episode (its only one, by default)
        ep_true = true[ep]
        for det, tau in zip(ep_detectors.detectors, ep_true, strict=True):
            if type(det) in REFERENCES:  # told the truth: the library's references only
                det.reveal(int(tau))
        if len(ep):
            held = ep_detectors.beliefs()  # through the episode
            detected_steps[ep, e] = held.argmax(axis=1)[:, None]
            flagged_steps[ep, e] = ep_detectors.novel()[:, None]
        policies = ep_detectors.choices()
        first = first_choices(st_detectors) if len(st) else np.zeros(0, np.int64)
        # An episode is a function of (run, episode, policy) alone: the layout, the schedule
        # and the predators' noise come from the run's seeds and the agents are
        # deterministic. So the detectors of a run that choose the same policy share one
        # played episode, the step-level ones until they switch (`detection.step_play`).
        keys, key_of = np.unique(np.concatenate([ep_run_of, run_of[st]]) * n_types
                                 + np.concatenate([policies, first]), return_inverse=True)
        ep_key_of, st_key_of = key_of[:len(ep)], key_of[len(ep):]
        key_run, key_policy = keys // n_types, keys % n_types
        key_wants = {s: np.zeros(len(keys), dtype=bool) for s in wants}
        for s, rows in wants.items():
            np.logical_or.at(key_wants[s], ep_key_of, rows)
        key_fork = np.flatnonzero(key_wants["similarity"])
        vec = VectorPredatorPrey(len(keys), config=library.world)
        key_seeds = layout_seeds[key_run, e].tolist()
        candidates = None
        if len(st):
            shared = play_shared_episode(
                vec, agents, key_policy, key_seeds, types[key_run, e], st_detectors, st_key_of,
                first, np.bincount(ep_key_of, minlength=len(keys)) > 0, library, models, rho,
                fork_worlds=key_fork, planned=np.flatnonzero(key_wants["moves"]
                                                             | key_wants["ideal"]),
                names=played_names, keep_synced=bool(observers))
            played, candidates, episode = shared.played, shared.candidates, shared.step
        else:
            played = play_episodes(vec, agents, key_policy, key_seeds,
                                   [played_names[t] for t in types[key_run, e, 0]],
                                   fork_worlds=key_fork,
                                   step_opponents=(None if config.switch_steps is None else
                                                   [[played_names[t] for t in types[r, e]]
                                                    for r in key_run]))
        if len(ep):
            signals = _signals(played, agents, key_policy, key_wants, key_fork, models, rho,
                               library, candidates)
            signals = _per_world(signals, ep_key_of, key_fork, wants)
            ep_detectors.update(episode_signals(signals, policies))
            beliefs = ep_detectors.beliefs()
            rewards[ep, e] = signals["reward"]
            flagged[ep, e] = ep_detectors.novel()
            detected[ep, e] = np.where(ep_true == UNKNOWN, flagged[ep, e],
                                       beliefs.argmax(axis=1) == ep_true)
            right_policy[ep, e] = (policies[:, None] == types[ep_run_of, e]).mean(axis=1)
            if observers:
                record = EpisodeRecord(interval, e, ep_detector_of, runs.start + ep_run_of,
                                       ep_true, policies,
                                       beliefs, played.select(ep_key_of, wants["similarity"]),
                                       signals, novel=flagged[ep, e])
                for observer in observers:
                    observer(record)
        if len(st):
            rewards[st, e] = episode.rewards
            beliefs = np.array([detectors[w].belief() for w in st])
            flagged[st, e] = episode.novel[:, -1]
            detected[st, e] = np.where(true[st] == UNKNOWN, flagged[st, e],
                                       beliefs.argmax(axis=1) == true[st])
            right_policy[st, e] = (episode.policies == types[run_of[st], e]).mean(axis=1)
            detected_steps[st, e] = episode.detected
            flagged_steps[st, e] = episode.novel
            if observers:
                record = EpisodeRecord(interval, e, [detector_of[w] for w in st],
                                       runs.start + run_of[st],
                                       true[st], episode.policies[:, -1], beliefs,
                                       episode.played,
                                       {"reward": episode.rewards, "caught": episode.caught},
                                       step_beliefs=episode.beliefs,
                                       step_policies=episode.policies, synced=episode.synced,
                                       novel=flagged[st, e], step_novel=episode.novel)
                for observer in observers:
                    observer(record)
            del shared, episode
        del vec, played  # this episode's worlds, freed by the next line
        gc.collect()

    worlds_axis = (len(config.detectors), len(runs))  # the worlds were (detector, run) pairs
    measured = (rewards, detected, right_policy, detected_steps, flagged, flagged_steps)
    return {m: a.reshape(*worlds_axis, *a.shape[1:])
            for m, a in zip(MEASURES, measured, strict=True)}


def merge_runs(parts: Sequence[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """The `play_runs` measures of consecutive blocks of runs, as one (in the parts' order)."""
    return {m: np.concatenate([p[m] for p in parts], axis=1) for m in MEASURES}


def summarise(
    library: Library, config: ExperimentConfig, interval: int, played: dict[str, np.ndarray]
) -> tuple[dict[str, dict], dict[str, dict], dict[str, dict]]:
    """`run_interval`'s (results, steps, runs) from the `play_runs` measures of all the runs."""
    names = library.names
    n_types, runs = len(names), config.runs
    steps = library.world.episode_steps
    types = _true_types(config, interval, [*names, *config.novel], steps, range(runs))
    truth = np.where(types < n_types, types, UNKNOWN)
    results, step_results, per_run = {}, {}, {}
    horizon = steps * interval if config.switch_steps is None else config.switch_steps
    true_by_step = truth.reshape(runs, -1)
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
    order = (order_indices(config.order, names) if config.order is not None
             else None if config.switch_steps is not None else default_order(interval, names))
    for r in runs:
        rng = np.random.default_rng(_seed_tree(config.seed, _SCHEDULE, interval, r))
        if config.switch_steps is None:
            by_episode = schedule(config.episodes_at(interval), interval, n_types, rng, order)
            out.append(np.repeat(by_episode[:, None], steps, axis=1))
        else:
            out.append(step_schedule(config.episodes, steps, config.switch_steps, n_types, rng,
                                     order))
    return np.stack(out)


def episode_signals(signals: dict[str, np.ndarray],
                    policies: np.ndarray) -> list[EpisodeSignals]:
    """Every world's `EpisodeSignals` from its columns of `_per_world`'s signals."""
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


def _signals(
    played: PlayedEpisodes,
    agents: Sequence[Agent],
    policies: np.ndarray,
    wants: dict[str, np.ndarray],
    similarity_rows: np.ndarray,
    models: OfflineModels,
    rho: SightingModels,
    library: Library,
    candidates: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """The signals of every world's episode that some detector needs (NaN elsewhere; None for
    the per-world arrays: sightings, library accuracies and move likelihoods); `candidates`,
    the synced planning world's predictions of the worlds that want moves scored, if the
    episode's player has them already (`_move_signals`)."""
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
        world = library.world
        owner, features, actions = sightings(played, world.predator_speed * world.dt)
        mine = wants["sightings"][owner]  # only the Deep BPR+ worlds' sightings
        l_t = rho.log_likelihoods(owner[mine], features[mine], actions[mine], n)
        for w in np.flatnonzero(wants["sightings"]).tolist():
            signals["sightings"][w] = l_t[w]
    for signal, values in _move_signals(played, wants, models, library, candidates).items():
        for w, v in values.items():
            signals[signal][w] = v[0] if signal.endswith("_none") else v
    return signals


def _move_signals(
    played: PlayedEpisodes,
    wants: dict[str, np.ndarray],
    models: OfflineModels,
    library: Library,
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
    world = library.world
    obs, actions = played.obs[:, rows], played.actions[:, rows]
    moves = seen_moves(obs, world)  # (T, M, 3) the moves that are scored
    learned = (models.move_models.move_probabilities(obs[:-1], moves)
               if wants["moves"][rows].any() else None)
    exact = (move_probabilities(obs[:-1], library.names, world)
             if wants["ideal"][rows].any() else None)
    if candidates is None:
        candidates = candidate_moves(obs, actions, world)
    scored = scored_moves(candidates, obs, models.move_noise, world,
                          learned=learned, exact=exact)
    seen = moves.sum(axis=(0, 2))
    return {"moves_seen": {int(w): float(seen[m]) for m, w in enumerate(rows)},
            **{signal: {int(w): _over_steps(per_step[:, :, m])
                        for m, w in enumerate(rows) if wants[signal.removesuffix("_none")][w]}
               for signal, per_step in scored.items()}}


def _over_steps(values: np.ndarray) -> np.ndarray:
    """(n,) sums of (n, T) per-step values, in the same order whatever the batch's width."""
    return np.ascontiguousarray(values).sum(axis=1)


def _per_world(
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
    held = [name for name in config.novel if name in names]
    if held:
        raise ValueError(f"--novel {held[0]!r}: the library holds a pair for it (a novel "
                         "opponent is one it has never met)")
    if config.order is not None:
        order_indices(config.order, [*names, *config.novel])


def _shard_worker(library: Library, config: ExperimentConfig, shard: Shard
                  ) -> dict[str, np.ndarray]:
    # A spawned process, or a Ray worker, starts with the built-in detectors and opponents only.
    load_plugins((*config.opponent_plugins, *config.plugins))
    return play_runs(library, config, shard.interval, shard.runs, progress=False)


def blocks(config: ExperimentConfig) -> list[tuple[str, int]]:
    """(results key, the `interval` argument of `run_interval`) of every block of runs: the
    intervals, or the one block "K steps" when the predators switch every K steps."""
    if config.switch_steps is not None:
        return [(f"{config.switch_steps} steps", config.switch_steps)]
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
    default `auto_shard_runs` for `workers`), played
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
        shard_runs, store = config.runs, None
    elif shard_runs is None:
        shard_runs = auto_shard_runs(config.runs, len(keys), workers)
    shards = plan(keys, config.runs, shard_runs)
    done = {} if store is None else {s: m for s in shards if (m := store.load(s)) is not None}
    todo = [s for s in shards if s not in done]
    summaries: dict[str, tuple[dict, dict, dict]] = {}
    bar = tqdm(total=len(shards), initial=len(done), desc="shards", unit="shard",
               disable=not progress or len(shards) == 1)

    def summarise_ready() -> None:  # a block whose shards are all in, its measures then freed
        for key, interval in keys:
            mine = [s for s in shards if s.key == key]
            if key not in summaries and all(s in done for s in mine):
                summaries[key] = summarise(library, config, interval,
                                           merge_runs([done.pop(s) for s in mine]))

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
                finished(s, play_runs(library, config, s.interval, s.runs, observers=observers,
                                      progress=progress))
        else:
            with nullcontext(pool) if pool is not None else worker_pool(workers) as processes:
                futures = {processes.submit(_shard_worker, library, config, s): s for s in todo}
                for future in as_completed(futures):
                    finished(futures[future], future.result())
    results, steps, runs = ({key: summaries[key][k] for key, _ in keys} for k in range(3))
    return ExperimentResults(asdict(config), library.names, results, steps, runs)
