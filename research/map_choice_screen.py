"""Screen the response rule: BPR-EI's choice against the likeliest type's (`detection.map_choice`).

Plays `bayeslab protocol`'s runs (`detection.protocol.run_protocol`) with `bayes-lab-sync`,
`bayes-lab-sync-map` and `oracle` (and `--step` adds the two step forms) and prints each row's
average return per episode at every ratio. The library is `--library`, its types the seen
half of `--pool` split at `--split`.

Usage (tuning seed 9680; the pool of 20's seen half, a library of 10 types):
    .venv/bin/python research/map_choice_screen.py --library runs/seen-library \
        --pool-of-20 --ratios 10:0,0:10 --seeds 2 --runs 4 --seed 9680
"""

from __future__ import annotations

import argparse

from protocol_screens import PLUGINS, add_pool_arguments, pool_halves

from detection.protocol import ProtocolConfig, run_protocol
from learning.library import load_library


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_pool_arguments(parser, episodes=100, seed=9680)
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--step", action="store_true", help="the step forms too")
    args = parser.parse_args()
    seen, unseen = pool_halves(args)
    detectors = ("bayes-lab-sync", "bayes-lab-sync-map", "oracle")
    if args.step:
        detectors += ("bayes-lab-sync-step", "bayes-lab-sync-step-map")
    config = ProtocolConfig(tuple(seen), tuple(unseen), ratios=args.ratios,
                            switch_every=(args.switch_every,), seeds=args.seeds,
                            runs=args.runs, episodes=args.episodes, seed=args.seed,
                            detectors=detectors, opponent_plugins=PLUGINS)
    report = run_protocol(load_library(args.library), config, progress=False)
    print("| row | " + " | ".join(f"{s}:{u}" for s, u in args.ratios) + " |")
    for name in (*detectors, "best-single"):
        print(f"| {name} | " + " | ".join(
            f"{row['detectors'][name]['return']['mean']:.3f}" for row in report["rows"]) + " |")


if __name__ == "__main__":
    main()
