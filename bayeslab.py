"""The `bayeslab` command: parses arguments into the packages' configs and calls them."""

from __future__ import annotations

import argparse
import sys
from typing import NoReturn

import numpy as np


def _demo(args: argparse.Namespace) -> int:
    """A seeded rollout of the world: a random prey against each predator policy."""
    from sim import OPPONENT_NAMES, PredatorPreyEnv

    rng = np.random.default_rng(args.seed)
    print(f"demo: {args.episodes} episodes per opponent, uniformly random prey, seed {args.seed}")
    for name in OPPONENT_NAMES:
        env = PredatorPreyEnv(opponent=name)
        returns = []
        for episode in range(args.episodes):
            env.reset(seed=args.seed + episode)
            total, done = 0.0, False
            while not done:
                _, reward, terminated, truncated, _ = env.step(int(rng.integers(5)))
                total += reward
                done = terminated or truncated
            returns.append(total)
        shown = " ".join(f"{r:.1f}" for r in returns)
        print(f"  {name:>16}: mean {np.mean(returns):8.2f}  episodes: {shown}")
    return 0


class _Parser(argparse.ArgumentParser):
    """Bad arguments end in one line on stderr (argparse would print the usage too)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="bayeslab", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True)
    demo = commands.add_parser("demo", help="seeded demo rollouts of the world")
    demo.add_argument("--episodes", type=int, default=5, help="episodes per opponent policy")
    demo.add_argument("--seed", type=int, default=0, help="seed of layouts and prey actions")
    demo.set_defaults(run=_demo)
    from viz.cli import add_record_parser

    add_record_parser(commands)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except (ValueError, FileNotFoundError) as error:
        print(f"bayeslab: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
