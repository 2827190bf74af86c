"""What the protocol's screens share: their library and pool options and the pool's halves.

Imported by `map_choice_screen.py` and `search_margin_screen.py` (run from this folder, which
Python puts first on the path).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from bayeslab.arguments import ratios
from learning.library import DEFAULT_LIBRARY
from sim.plugins import load_plugins

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
PLUGINS = ("sim.pool", str(EXAMPLES / "chaser.py"), str(EXAMPLES / "ambush.py"))
"""The pool's plugins, for this process and every worker."""


def add_pool_arguments(parser: argparse.ArgumentParser, *, episodes: int, seed: int) -> None:
    """--library, --pool-of-20, --split, --ratios, --switch-every, --runs, --episodes, --seed."""
    parser.add_argument("--library", default=str(DEFAULT_LIBRARY))
    parser.add_argument("--pool-of-20", action="store_true",
                        help="the pool of 20 split at --split (default: seven teams, split 41)")
    parser.add_argument("--split", type=int, default=None)
    parser.add_argument("--ratios", type=ratios, default=((4, 0), (0, 3)))
    parser.add_argument("--switch-every", type=int, default=20)
    parser.add_argument("--runs", type=int, default=4)
    parser.add_argument("--episodes", type=int, default=episodes)
    parser.add_argument("--seed", type=int, default=seed)


def pool_halves(args: argparse.Namespace) -> tuple[list[str], list[str]]:
    """The pool's plugins loaded, its seen and unseen halves (`sim.pool.split`): the pool of 20
    split at --split (0 by default), or `sim.pool.SEVEN` split at SEVEN_SPLIT."""
    load_plugins(PLUGINS)
    from sim.pool import POOL, SEVEN, SEVEN_SPLIT, split

    if args.pool_of_20:
        return split(list(POOL), 0 if args.split is None else args.split)
    return split(list(SEVEN), SEVEN_SPLIT if args.split is None else args.split)
