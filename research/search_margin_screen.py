"""Screen the search's trust margin (`detection.search.SearchConfig.margin`).

Plays the protocol's runs (`detection.protocol.experiment_config`) of one step-level detector
without search and with search at every margin of `--margins`, and prints its average return
per episode at every ratio. The library is `--library`, its types the seen half of the pool
(`--pool-of-20`: the pool of 20 split at `--split`; by default seven teams split so that the
shipped library's four are seen).

Usage (tuning seed 9720; the pool of 20's seen half, a library of 10 types):
    .venv/bin/python research/search_margin_screen.py --library runs/seen-library \
        --pool-of-20 --ratios 10:0,0:10 --runs 4 --episodes 40 --seed 9720
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import numpy as np

from bayeslab.arguments import ratios, search
from detection.experiment import blocks, run_experiment
from detection.protocol import ProtocolConfig, experiment_config, protocol_detectors
from learning.library import DEFAULT_LIBRARY, load_library
from sim.plugins import load_plugins

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
PLUGINS = ("sim.pool", str(EXAMPLES / "chaser.py"), str(EXAMPLES / "ambush.py"))


def average_return(library, experiment, workers: int) -> float:
    """The detector's average return per episode over every run of `experiment`."""
    ((key, _),) = blocks(experiment)
    runs = run_experiment(library, experiment, workers=workers, progress=False).runs[key]
    (detector,) = experiment.detectors
    return float(np.mean(runs[detector]["episodic_reward"]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--library", default=str(DEFAULT_LIBRARY))
    parser.add_argument("--pool-of-20", action="store_true",
                        help="the pool of 20 split at --split (default: seven teams, split 41)")
    parser.add_argument("--split", type=int, default=None)
    parser.add_argument("--ratios", type=ratios, default=((4, 0), (0, 3)))
    parser.add_argument("--switch-every", type=int, default=20)
    parser.add_argument("--runs", type=int, default=4)
    parser.add_argument("--episodes", type=int, default=40)
    parser.add_argument("--seed", type=int, default=9720)
    parser.add_argument("--detector", default="bayes-lab-sync-step-map")
    parser.add_argument("--search", type=search, default=search("3,3"), metavar="M,L")
    parser.add_argument("--margins", type=float, nargs="+", default=[0.0, 0.25, 0.5, 1.0, 2.0])
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    load_plugins(PLUGINS)
    from sim.pool import POOL, SEVEN, SEVEN_SPLIT, split

    pool = list(POOL) if args.pool_of_20 else list(SEVEN)
    seen, unseen = split(pool, args.split if args.split is not None
                         else 0 if args.pool_of_20 else SEVEN_SPLIT)
    config = ProtocolConfig(tuple(seen), tuple(unseen), ratios=args.ratios,
                            switch_every=(args.switch_every,), seeds=1, runs=args.runs,
                            episodes=args.episodes, seed=args.seed,
                            detectors=(args.detector,), opponent_plugins=PLUGINS)
    library = load_library(args.library)
    print(f"{args.detector}, search {args.search.rollouts},{args.search.depth}")
    print("| ratio | search | return per episode |")
    with protocol_detectors():
        for s, u in args.ratios:
            plain = replace(experiment_config(config, (s, u), args.switch_every),
                            detectors=(args.detector,))
            print(f"| {s}:{u} | off | {average_return(library, plain, args.workers):.3f} |",
                  flush=True)
            for margin in args.margins:
                searched = replace(plain, search=replace(args.search, margin=margin))
                print(f"| {s}:{u} | margin {margin:g} | "
                      f"{average_return(library, searched, args.workers):.3f} |", flush=True)


if __name__ == "__main__":
    main()
