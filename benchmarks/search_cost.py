"""What decision-time search (`detection.search`, `--search M,L`) costs a step-level detector.

Times one interval of the online experiment (`detection.experiment.run_interval`) with the
step-level detectors alone, first without search (the reference), then with every (M, L) of
`--grid`, one after the other in this process on one thread, `--repeats` times over. Prints
the median milliseconds per step of each and its ratio to the reference's median: the cost of
a step with search over the same step form without it, and how it grows with M and L.

Usage:
    .venv/bin/python benchmarks/search_cost.py [--runs 8] [--episodes 4] [--seed 0]
        [--grid 3,3 1,3 5,3 3,1 3,5] [--repeats 3] [--detectors NAME ...]
"""

from __future__ import annotations

import argparse
import statistics
import time
from dataclasses import replace

import torch

import bayeslab
from detection.experiment import ExperimentConfig, run_interval
from detection.search import SearchConfig

STEP_LEVEL = ("bayes-lab-sync-step", "bayes-okr")


def timed(library, config: ExperimentConfig) -> float:
    start = time.perf_counter()
    run_interval(library, config, config.intervals[0], progress=False)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=8)
    parser.add_argument("--episodes", type=int, default=4)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--grid", nargs="+", type=SearchConfig.parse,
                        default=[SearchConfig.parse(g) for g in ("3,3", "1,3", "5,3", "3,1",
                                                                 "3,5")])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--detectors", nargs="+", default=list(STEP_LEVEL))
    args = parser.parse_args()
    torch.set_num_threads(1)
    library = bayeslab.load_library()
    config = ExperimentConfig(runs=args.runs, intervals=(4,), episodes=args.episodes,
                              seed=args.seed, detectors=tuple(args.detectors))
    steps = args.runs * args.episodes * library.world.episode_steps * len(args.detectors)
    timed(library, config)  # warm the caches and the lazy imports
    configs = [config] + [replace(config, search=search) for search in args.grid]
    seconds = [[] for _ in configs]
    for _ in range(args.repeats):  # interleaved, so that a slow spell of the machine hits all
        for times, c in zip(seconds, configs, strict=True):
            times.append(timed(library, c))
    reference, *searched = map(statistics.median, seconds)
    print(f"{args.runs} runs x {args.episodes} episodes, {', '.join(args.detectors)}, "
          f"median of {args.repeats}")
    print(f"{'search':>8} {'ms/step':>9} {'ratio':>7}")
    print(f"{'off':>8} {1000 * reference / steps:9.3f} {1.0:7.2f}")
    for search, median in zip(args.grid, searched, strict=True):
        print(f"{search.rollouts},{search.depth:<6} {1000 * median / steps:9.3f} "
              f"{median / reference:7.2f}")


if __name__ == "__main__":
    main()
