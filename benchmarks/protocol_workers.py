"""How the in-context protocol's time falls with the processes that play it.

Plays one protocol (`detection.protocol.run_protocol`) with each of `--workers`, one after the
other in this process, checks that every count gives the rows of the first, and prints the
seconds of each and the speed-up against the first count over the ratio of the counts (1.0 is
linear). By default: the shipped library, a pool of seven whose split at seed 41 leaves its
four types seen, every detector.

Usage:
    .venv/bin/python benchmarks/protocol_workers.py [--workers 1 2] [--library PATH]
        [--pool NAME ...] [--split 41] [--ratios 4:0,2:2,0:3] [--seeds 5] [--runs 4]
        [--episodes 20] [--seed 0] [--opponent-plugin MODULE ...] [--detectors NAME ...]
"""

from __future__ import annotations

import argparse
import time

import torch

from bayeslab.arguments import ratios
from detection.protocol import ProtocolConfig, run_protocol
from learning.library import DEFAULT_LIBRARY, load_library
from sim.plugins import load_plugins
from sim.pool import SEVEN, SEVEN_SPLIT, split


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--library", default=str(DEFAULT_LIBRARY))
    parser.add_argument("--pool", nargs="+", default=list(SEVEN))
    parser.add_argument("--split", type=int, default=SEVEN_SPLIT)
    parser.add_argument("--ratios", type=ratios, default=((4, 0), (2, 2), (0, 3)))
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--runs", type=int, default=4)
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--opponent-plugin", nargs="+", default=["sim.pool"])
    parser.add_argument("--detectors", nargs="+", default=None)
    args = parser.parse_args()
    torch.set_num_threads(1)
    load_plugins(args.opponent_plugin)
    seen, unseen = split(args.pool, args.split)
    config = ProtocolConfig(tuple(seen), tuple(unseen), ratios=args.ratios, seeds=args.seeds,
                            runs=args.runs, episodes=args.episodes, seed=args.seed,
                            detectors=tuple(args.detectors) if args.detectors else None,
                            opponent_plugins=tuple(args.opponent_plugin))
    library = load_library(args.library)
    first, seconds = None, []
    for workers in args.workers:
        start = time.perf_counter()
        report = run_protocol(library, config, workers=workers, progress=False)
        seconds.append(time.perf_counter() - start)
        first = first or report
        if report != first:
            raise SystemExit(f"{workers} workers gave other rows than {args.workers[0]}")
        speed_up = seconds[0] / seconds[-1] / (workers / args.workers[0])
        print(f"{workers} worker(s): {seconds[-1]:.1f} s; speed-up over the workers' ratio "
              f"{speed_up:.2f}", flush=True)


if __name__ == "__main__":
    main()
