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

import numpy as np
from protocol_screens import PLUGINS, add_pool_arguments, pool_halves

from bayeslab.arguments import search
from detection.experiment import blocks, run_experiment
from detection.protocol import ProtocolConfig, experiment_config, protocol_detectors
from learning.library import load_library


def average_return(library, experiment, workers: int) -> float:
    """The detector's average return per episode over every run of `experiment`."""
    ((key, _),) = blocks(experiment)
    runs = run_experiment(library, experiment, workers=workers, progress=False).runs[key]
    (detector,) = experiment.detectors
    return float(np.mean(runs[detector]["episodic_reward"]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_pool_arguments(parser, episodes=40, seed=9720)
    parser.add_argument("--detector", default="bayes-lab-sync-step-map")
    parser.add_argument("--search", type=search, default=search("3,3"), metavar="M,L")
    parser.add_argument("--margins", type=float, nargs="+", default=[0.0, 0.25, 0.5, 1.0, 2.0])
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    seen, unseen = pool_halves(args)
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
