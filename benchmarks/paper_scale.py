"""What the online experiment costs at the paper's scale, in the checkout this script is run in.

Times `detection.experiment.run_experiment` (the experiment alone: no figures, no files but the
results) of `--runs` runs at the paper's four intervals with `--workers` processes, and writes
its results.json content to `--out`. Its reference is another run of it, one right after the
other on the same machine: `--detectors eight` against `--detectors all`, or the same command
in another checkout (a `git worktree`).

Usage:
    .venv/bin/python benchmarks/paper_scale.py [--runs 500] [--episodes 20] [--seed 5000]
        [--workers 2] [--detectors eight|all|NAME ...] --out FILE
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from detection.detectors import DETECTORS, EIGHT_DETECTORS
from detection.experiment import ExperimentConfig, run_experiment
from learning.library import DEFAULT_LIBRARY, load_library


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=500)
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=5000)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--detectors", nargs="+", default=["eight"],
                        help="'eight' (the paper's eight), 'all' (every detector of this "
                             "checkout) or names")
    parser.add_argument("--out", required=True, help="where the results go (JSON)")
    args = parser.parse_args()
    named = {"eight": EIGHT_DETECTORS, "all": tuple(DETECTORS)}
    if args.detectors[0] in named and len(args.detectors) > 1:
        parser.error(f"--detectors {args.detectors[0]} takes no other name")
    names = named.get(args.detectors[0], tuple(args.detectors))
    config = ExperimentConfig(runs=args.runs, episodes=args.episodes, seed=args.seed,
                              detectors=names)
    library = load_library(DEFAULT_LIBRARY)
    start = time.perf_counter()
    results = run_experiment(library, config, workers=args.workers, progress=False)
    elapsed = time.perf_counter() - start
    Path(args.out).write_text(results.to_json())
    print(f"{len(names)} detectors, {args.runs} runs x {args.episodes} episodes at "
          f"{len(config.intervals)} intervals, {args.workers} processes: {elapsed:.1f} s; "
          f"results in {args.out}")


if __name__ == "__main__":
    main()
