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
from pathlib import Path

from bayeslab.arguments import ratios
from detection.protocol import ProtocolConfig, run_protocol
from learning.library import DEFAULT_LIBRARY, load_library
from sim.plugins import load_plugins

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
PLUGINS = ("sim.pool", str(EXAMPLES / "chaser.py"), str(EXAMPLES / "ambush.py"))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--library", default=str(DEFAULT_LIBRARY))
    parser.add_argument("--pool-of-20", action="store_true",
                        help="the pool of 20 split at --split (default: seven teams, split 41)")
    parser.add_argument("--split", type=int, default=None)
    parser.add_argument("--ratios", type=ratios, default=((4, 0), (0, 3)))
    parser.add_argument("--switch-every", type=int, default=20)
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--runs", type=int, default=4)
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=9680)
    parser.add_argument("--step", action="store_true", help="the step forms too")
    args = parser.parse_args()
    load_plugins(PLUGINS)
    from sim.pool import POOL, SEVEN, SEVEN_SPLIT, split

    pool = list(POOL) if args.pool_of_20 else list(SEVEN)
    seen, unseen = split(pool, args.split if args.split is not None
                         else 0 if args.pool_of_20 else SEVEN_SPLIT)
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
