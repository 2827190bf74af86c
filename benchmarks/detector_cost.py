"""What each detector's episodes cost, as a ratio to Bayes-Lab's measured in the same run.

Plays one interval of the online experiment (`detection.experiment.run_interval`) with one
detector at a time (`--runs` runs of `--episodes` episodes), so that each is timed with all it
needs (its played episodes, its signals, its planning), then the paper's eight detectors
together and every detector together, side by side. Ratios, not seconds, are the result: this
machine's timings vary by about 10% from run to run.

Usage:
    .venv/bin/python benchmarks/detector_cost.py [--runs 20] [--episodes 20] [--detectors ...]
        [--repeat 1]
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from detection.detectors import DETECTORS, EIGHT_DETECTORS
from detection.experiment import ExperimentConfig, run_interval
from learning.library import DEFAULT_LIBRARY, load_library


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=20)
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--interval", type=int, default=10)
    parser.add_argument("--detectors", nargs="+",
                        default=["bayes-lab", "bayes-lab-sync", "ideal-observer",
                                 "bayes-lab-sync-step", "ideal-observer-step", "bayes-okr"])
    parser.add_argument("--library", default=str(DEFAULT_LIBRARY))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeat", type=int, default=1,
                        help="time each detector alone this many times, interleaved")
    args = parser.parse_args()
    torch.set_num_threads(1)
    library = load_library(args.library)

    def timed(detectors: tuple[str, ...]) -> float:
        config = ExperimentConfig(runs=args.runs, intervals=(args.interval,),
                                  episodes=args.episodes, detectors=detectors, seed=args.seed)
        start = time.perf_counter()
        run_interval(library, config, args.interval, progress=False)
        return time.perf_counter() - start

    timed(("bayes-lab",))  # warm-up: imports, first allocations
    asked = list(dict.fromkeys(["bayes-lab", *args.detectors]))
    times: dict[str, list[float]] = {d: [] for d in asked}
    for _ in range(args.repeat):  # interleaved, so that a slow spell slows every detector
        for d in asked:
            times[d].append(timed((d,)))
    alone = {d: statistics.median(t) for d, t in times.items()}
    reference = alone["bayes-lab"]
    print(f"one interval ({args.interval}), {args.runs} runs x {args.episodes} episodes, "
          f"each detector alone (median of {args.repeat}); ratio to bayes-lab's "
          f"{reference:.1f} s:")
    for d in args.detectors:
        print(f"  {d:22s} {alone[d]:7.1f} s  {alone[d] / reference:5.2f}")
    eight, every = timed(EIGHT_DETECTORS), timed(tuple(DETECTORS))
    print(f"the paper's eight together: {eight:.1f} s; all {len(DETECTORS)} together: "
          f"{every:.1f} s; ratio {every / eight:.2f}")


if __name__ == "__main__":
    main()
