"""The `bayeslab` command's argument types, and the options several commands share."""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np


def _int_from(text: str, least: int) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < least:
        raise argparse.ArgumentTypeError(f"must be at least {least}, got {value}")
    return value


def positive_int(text: str) -> int:
    """argparse type of a count: an integer of at least 1 (else argparse's one-line error)."""
    return _int_from(text, 1)


def sample_size(text: str) -> int:
    """argparse type of a sample with a standard error: an integer of at least 2."""
    return _int_from(text, 2)


def seed_int(text: str) -> int:
    """argparse type of a seed: an integer of at least 0, as `numpy.random.SeedSequence` takes."""
    return _int_from(text, 0)


def search(text: str):
    """argparse type of `--search M,L` (`detection.search.SearchConfig.parse`): M and L at
    least 1, else argparse's one-line error."""
    from detection.search import SearchConfig

    try:
        return SearchConfig.parse(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def add_search_argument(parser: argparse.ArgumentParser) -> None:
    """Add `--search M,L` to a command that plays detectors."""
    parser.add_argument("--search", type=search, default=None, metavar="M,L",
                        help="every detector searches before each step: M rollouts "
                             "of L steps per move in the synced planning world, and plays the "
                             "best move where its value beats the response's own by the margin "
                             "(detection.search; off by default)")


def add_opponent_plugin_argument(parser: argparse.ArgumentParser) -> None:
    """Add `--opponent-plugin MODULE` (repeatable) to a command that plays opponents."""
    parser.add_argument("--opponent-plugin", action="append", default=[], metavar="MODULE",
                        help="a module (dotted name, or a .py file) that registers predator "
                             "policies of your own with sim.opponents.register_opponent; "
                             "loaded in every worker process; repeatable")


def load_opponent_plugins(args: argparse.Namespace, *names: str) -> tuple[str, ...]:
    """Load the --opponent-plugin modules and play every policy named a few steps
    (`sim.worlds.check_opponents`): an unknown name or a policy that returns bad actions ends
    here, in one line, before anything is computed or written.

    Returns:
        The plugins, for the worker processes.
    """
    from sim import DEFAULT_CONFIG
    from sim.plugins import load_plugins
    from sim.worlds import check_opponents

    plugins = tuple(getattr(args, "opponent_plugin", ()))
    load_plugins(plugins)
    check_opponents(names, DEFAULT_CONFIG)
    return plugins


WARM_START_CHOICES = ("copy", "kickstart")
"""`extend --warm-start` values: `learning.train.WARM_STARTS` (not imported, to keep torch out
of argument parsing)."""


def nonnegative_float(text: str) -> float:
    """argparse type of a weight: a finite number of at least 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (np.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text}")
    return value


def intervals(text: str) -> tuple[int, ...]:
    intervals = tuple(positive_int(v) for v in text.split(","))
    twice = sorted({i for i in intervals if intervals.count(i) > 1})
    if twice:
        raise argparse.ArgumentTypeError(f"interval {twice[0]} is given twice")
    return intervals


def switch_every(text: str) -> tuple[int | str, ...]:
    """`E,E,...`: the protocol's episodes between switches, each a positive integer or
    `random`."""
    try:
        values = tuple(v if v == "random" else positive_int(v) for v in text.split(","))
    except argparse.ArgumentTypeError as error:
        raise argparse.ArgumentTypeError(f"{error} (an E is a positive integer or 'random')") \
            from None
    twice = sorted({str(v) for v in values if values.count(v) > 1})
    if twice:
        raise argparse.ArgumentTypeError(f"E {twice[0]} is given twice")
    return values


def ratios(text: str) -> tuple[tuple[int, int], ...]:
    """`S:U,S:U,...`: the protocol's seen:unseen ratios."""
    out = []
    for part in text.split(","):
        seen, colon, unseen = part.partition(":")
        if not colon or not seen.isdigit() or not unseen.isdigit():
            raise argparse.ArgumentTypeError(f"a ratio is seen:unseen (as 10:5), got {part!r}")
        out.append((int(seen), int(unseen)))
    return tuple(out)


def add_evaluate_record_arguments(parser: argparse.ArgumentParser) -> None:
    """Add `--record FILE.rrd` and `--record-runs K` to the `evaluate` parser.

    Args:
        parser: the parser (or sub-parser) of the experiment command.
    """
    parser.add_argument("--record", metavar="FILE.rrd", default=None,
                        help="also record the experiment into this rerun file (it is "
                             "then played in this process, whatever --workers says)")
    parser.add_argument("--record-runs", metavar="K", type=positive_int, default=1,
                        help="with --record: record the first K runs of every detector and "
                             "interval (default: %(default)s)")


def experiment_observers(args: argparse.Namespace, **options: Any) -> list:
    """The observers that `add_evaluate_record_arguments`' options ask for.

    Without `--record`: []. With it: one `viz.experiment_recording.ExperimentRecorder`, whose
    file appears when it is closed: call its `close()` after the experiment, or `abort()` if
    the experiment fails (it is also a context manager).

    Args:
        args: the parsed arguments (`record`, `record_runs`).
        options: passed to `ExperimentRecorder` (e.g. `config`, `names`).

    Raises:
        ValueError: a bad `--record` path (`ExperimentRecorder` checks `--record-runs`).
    """
    if getattr(args, "record", None) is None:
        return []
    from viz.policy_recording import rrd_path

    path = rrd_path(args.record, "--record")
    from viz.experiment_recording import ExperimentRecorder  # rerun only when recording

    return [ExperimentRecorder(path, record_runs=getattr(args, "record_runs", 1), **options)]
