"""What recording into a rerun .rrd file costs, relative to the work being recorded.

Two sections (`--section`, both by default):

* rollout: plays N episodes of a seeded random prey twice with the same seeds and actions: once
  plainly, once collecting every step in an `EpisodeBuffer` and writing each episode to a
  `Recorder` (including opening and closing the file).
* experiment: one interval of the online experiment (`detection.experiment.run_interval`, every
  detector, a few runs) twice: plainly, and observed by a `viz.experiment_recording.
  ExperimentRecorder` that records the first `--record-runs` runs of every detector (opening and
  closing the file included). The library is a small untrained one built from seeds (its
  networks cost what trained ones cost), or `--library PATH`. The two must give the same
  results.

Runs alternate, and the best of `--repeats` of each is kept, so that drift and one-off stalls
do not count. Both wall-clock and process CPU time are reported: on a shared machine the CPU
time (all of this process's threads, rerun's encoder included) is the steadier of the two. The
goal is a cost below 20% of the recorded work's own time.

Usage:
    .venv/bin/python benchmarks/recording_overhead.py [--episodes 100] [--repeats 7]
    .venv/bin/python benchmarks/recording_overhead.py --section experiment \
        [--experiment-runs 2] [--experiment-episodes 10] [--record-runs 1]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from sim import OPPONENT_NAMES, PredatorPreyEnv
from sim.actions import N_ACTIONS
from viz.recording import EpisodeBuffer, Recorder, run_episode

GOAL = 0.20


def _policy(seed: int) -> Callable[[np.ndarray], int]:
    """A uniformly random prey drawing from its own seeded generator."""
    rng = np.random.default_rng(seed)
    return lambda obs: int(rng.integers(N_ACTIONS))


class Clock:
    """Wall-clock and process CPU time (all threads: rerun encodes in threads of its own)."""

    def __init__(self) -> None:
        self.wall, self.cpu = time.perf_counter(), time.process_time()

    def lap(self) -> tuple[float, float]:
        """(wall, cpu) seconds since the clock started."""
        return time.perf_counter() - self.wall, time.process_time() - self.cpu


def plain(env: PredatorPreyEnv, episodes: int, seed: int) -> tuple[tuple[float, float], float]:
    """(wall, cpu) seconds for `episodes` rollouts without recording, and their summed return."""
    policy = _policy(seed)
    clock = Clock()
    total = sum(run_episode(env, policy, seed=seed + k) for k in range(episodes))
    return clock.lap(), total


def recorded(env: PredatorPreyEnv, episodes: int, seed: int, path: Path,
             batch_steps: int | None = None) -> tuple[tuple[float, float], float, float]:
    """(wall, cpu) seconds for the same rollouts recorded into `path`, the wall seconds spent
    writing (`write_episode` and `close`), and the summed return."""
    policy = _policy(seed)
    buffer = EpisodeBuffer()
    clock = Clock()
    writing = 0.0
    total = 0.0
    options = {} if batch_steps is None else {"batch_steps": batch_steps}
    recorder = Recorder(path, prefix="bench", config=env.config, **options)
    for k in range(episodes):
        total += run_episode(env, policy, seed=seed + k, buffer=buffer)
        t = time.perf_counter()
        recorder.write_episode(buffer)
        writing += time.perf_counter() - t
    t = time.perf_counter()
    recorder.close()
    writing += time.perf_counter() - t
    return clock.lap(), writing, total


def rollout_section(args: argparse.Namespace) -> None:
    """Time seeded rollouts plainly and with a `Recorder`; print the report."""
    env = PredatorPreyEnv(opponent=args.opponent)
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "bench.rrd"
        recorded(env, 2, args.seed, path)  # warm-up: imports, rerun's first stream
        plain(env, 2, args.seed)
        base, rec, write = [], [], []
        for _ in range(args.repeats):
            t, ret_plain = plain(env, args.episodes, args.seed)
            base.append(t)
            t, w, ret_rec = recorded(env, args.episodes, args.seed, path, args.batch_steps)
            rec.append(t)
            write.append(w)
            if ret_plain != ret_rec:  # same seeds must give the same rollouts
                raise SystemExit("recorded and plain rollouts differ")
        size = path.stat().st_size

    steps = args.episodes * env.config.episode_steps
    base_a, rec_a = np.array(base), np.array(rec)  # (repeats, 2): wall, cpu
    b, r = base_a.min(axis=0), rec_a.min(axis=0)
    cost = r / b - 1.0
    w = min(write)
    print(f"recording overhead: {args.episodes} episodes ({steps} steps) against "
          f"{args.opponent}, best of {args.repeats} runs of each")
    print(f"  rollout alone   {b[0]:7.3f} s wall, {b[1]:7.3f} s cpu  "
          f"({1e6 * b[0] / steps:5.1f} us/step)")
    print(f"  with recording  {r[0]:7.3f} s wall, {r[1]:7.3f} s cpu  "
          f"({1e6 * r[0] / steps:5.1f} us/step); writing {1e3 * w / args.episodes:.2f} "
          "ms/episode, the rest collecting")
    print(f"  file size       {size / 1e6:7.2f} MB ({size / args.episodes / 1e3:.1f} kB/episode)")
    print(f"  recording cost  {100 * cost[0]:5.1f} % of the rollout's wall time, "
          f"{100 * cost[1]:5.1f} % of its cpu time (goal < {100 * GOAL:.0f} %: "
          f"{'met' if cost.max() < GOAL else 'NOT met'})")
    print("  (the .rrd went to a temporary folder, removed on exit)")



def _library(path: str | None):
    """The library to play: `path`, or a small untrained one built from seeds (offline models
    fitted on 2 episodes a pair, enough for every detector to run)."""
    from detection.offline import OfflineConfig, fit_offline
    from learning.config import TrainConfig
    from learning.library import Library, TrainedPair, load_library
    from learning.networks import ModelConfig, build_models

    if path is not None:
        return load_library(path)
    pairs = {}
    for i, name in enumerate(OPPONENT_NAMES):
        policy, model = build_models(ModelConfig(), seed=i)
        pairs[name] = TrainedPair(name, policy, model, TrainConfig(opponent=name))
    library = Library(pairs)
    fit_offline(library, OfflineConfig(episodes=2, seed=1), progress=False)
    return library


def experiment_section(args: argparse.Namespace) -> float:
    """Time `run_interval` plainly and with an `ExperimentRecorder`; print the report.

    Returns:
        The larger of the wall and cpu costs (fraction of the plain run's time).
    """
    from detection.experiment import ExperimentConfig, run_interval
    from viz.experiment_recording import ExperimentRecorder

    library = _library(args.library)
    interval = args.interval
    config = ExperimentConfig(runs=args.experiment_runs, intervals=(interval,),
                              episodes=args.experiment_episodes, seed=args.seed)

    def plain_run() -> tuple[tuple[float, float], str]:
        clock = Clock()
        results = run_interval(library, config, interval, progress=False)
        return clock.lap(), json.dumps(results)

    def recorded_run(path: Path) -> tuple[tuple[float, float], str, int]:
        clock = Clock()
        with ExperimentRecorder(path, record_runs=args.record_runs,
                                config=library.world) as recorder:
            results = run_interval(library, config, interval, observers=[recorder],
                                   progress=False)
        return clock.lap(), json.dumps(results), recorder.episodes_recorded

    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "experiment.rrd"
        small = ExperimentConfig(runs=1, intervals=(interval,), episodes=1, seed=args.seed)
        with ExperimentRecorder(path) as warm:  # warm-up: imports, rerun's first stream
            run_interval(library, small, interval, observers=[warm], progress=False)
        base, rec = [], []
        recorded_episodes = 0
        for _ in range(args.repeats):
            t, plain_results = plain_run()
            base.append(t)
            t, rec_results, recorded_episodes = recorded_run(path)
            rec.append(t)
            if plain_results != rec_results:  # an observer must not change the experiment
                raise SystemExit("recorded and plain experiments differ")
        size = path.stat().st_size

    worlds = len(config.detectors) * config.runs
    b, r = np.array(base).min(axis=0), np.array(rec).min(axis=0)
    cost = r / b - 1.0
    print(f"experiment recording overhead: run_interval at interval {interval}, "
          f"{len(config.detectors)} detectors x {config.runs} runs = {worlds} worlds, "
          f"{config.episodes} episodes; recording the first {args.record_runs} run(s) of each "
          f"detector ({recorded_episodes} world-episodes); best of {args.repeats} runs of each")
    print(f"  run_interval alone    {b[0]:7.3f} s wall, {b[1]:7.3f} s cpu")
    print(f"  with the recorder     {r[0]:7.3f} s wall, {r[1]:7.3f} s cpu")
    print(f"  file size             {size / 1e6:7.2f} MB "
          f"({size / max(recorded_episodes, 1) / 1e3:.1f} kB/world-episode)")
    print(f"  recording cost        {100 * cost[0]:5.1f} % of run_interval's wall time, "
          f"{100 * cost[1]:5.1f} % of its cpu time (goal < {100 * GOAL:.0f} %: "
          f"{'met' if cost.max() < GOAL else 'NOT met'})")
    print("  (the .rrd went to a temporary folder, removed on exit)")
    return float(cost.max())


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--section", choices=("all", "rollout", "experiment"), default="all",
                        help="what to measure (default: %(default)s)")
    parser.add_argument("--episodes", type=int, default=100, help="episodes per rollout run")
    parser.add_argument("--repeats", type=int, default=7, help="runs of each kind; best is kept")
    parser.add_argument("--seed", type=int, default=0, help="seed of layouts and prey actions")
    parser.add_argument("--opponent", choices=OPPONENT_NAMES, default=OPPONENT_NAMES[0])
    parser.add_argument("--batch-steps", type=int, default=None,
                        help="the Recorder's batch_steps (default: the Recorder's own)")
    parser.add_argument("--experiment-runs", type=int, default=2,
                        help="experiment: runs per detector (default: %(default)s)")
    parser.add_argument("--experiment-episodes", type=int, default=10,
                        help="experiment: episodes per run (default: %(default)s)")
    parser.add_argument("--interval", type=int, default=5,
                        help="experiment: the switching interval (default: %(default)s)")
    parser.add_argument("--record-runs", type=int, default=1,
                        help="experiment: runs recorded per detector (default: %(default)s)")
    parser.add_argument("--library", default=None,
                        help="experiment: a policy library folder (default: an untrained one)")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)  # the machine is shared; small networks gain nothing from more

    if args.section in ("all", "rollout"):
        rollout_section(args)
    if args.section in ("all", "experiment"):
        experiment_section(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
