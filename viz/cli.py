"""The `record` and `replay` sub-commands, and `evaluate`'s recording options, for `bayeslab`.

`add_record_parser(subparsers)` adds both sub-commands; each sets `run`, a function of the parsed
arguments that returns the exit status and raises ValueError / FileNotFoundError on bad input
(the `bayeslab` command turns those into one stderr line and exit status 2).

`add_evaluate_record_arguments(parser)` adds `--record FILE.rrd` and `--record-runs K` to the
`evaluate` parser; `experiment_observers(args)` turns them into the observers to hand to
`detection.experiment.run_experiment` (an `ExperimentRecorder`, or none).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from sim import OPPONENT_NAMES, PredatorPreyEnv
from sim.actions import N_ACTIONS
from sim.opponents import opponent as registered_opponent

RANDOM_POLICY = "random"
"""`--policy` value of the uniformly random prey (no library needed)."""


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


def default_record_path(opponent: str, seed: int, policy: str = RANDOM_POLICY) -> Path:
    """Where `record` writes when `--out` is not given."""
    played = "" if policy == RANDOM_POLICY else f"_{policy}"
    return Path("runs") / f"record_{opponent}{played}_seed{seed}.rrd"


def _rrd_path(path: str | Path, option: str) -> Path:
    """`path` as an `.rrd` file to write, or a one-line ValueError naming `option`."""
    path = Path(path)
    if path.suffix != ".rrd":
        raise ValueError(f"{option} must name an .rrd file, got {path}")
    if path.is_dir():
        raise ValueError(f"{option} names a folder: {path}")
    return path


class _RandomPrey:
    """A uniformly random prey, its actions drawn from a generator seeded once."""

    where = None
    """No library: a random prey reads none."""

    def __init__(self, seed: int) -> None:
        self._rng = np.random.default_rng(seed)

    def reset(self) -> None:
        """Nothing to forget between episodes (the generator runs on)."""

    def __call__(self, obs: np.ndarray) -> int:
        return int(self._rng.integers(N_ACTIONS))


class _LibraryPrey:
    """A prey playing a library's response policy greedily in one world."""

    def __init__(self, policy: str, library: str | Path | None) -> None:
        import torch

        from learning.library import load_library

        torch.set_num_threads(1)  # the actions must not depend on the machine's cores
        from learning.library import DEFAULT_LIBRARY

        where = Path(library) if library is not None else DEFAULT_LIBRARY
        self.where = where
        """The library folder the policy comes from."""
        if not where.exists():
            raise FileNotFoundError(f"no policy library at {where}")
        loaded = load_library(where)
        try:
            self._agent = loaded[policy].agent()
        except KeyError:
            raise ValueError(f"the policy library at {where} has no policy {policy!r}; it "
                             f"has: {', '.join(loaded.names)}") from None

    def reset(self) -> None:
        """Start an episode: clears the opponent model's memory."""
        self._agent.reset(1)

    def __call__(self, obs: np.ndarray) -> int:
        return int(self._agent.act(obs[None])[0])


def record(opponent: str, episodes: int, seed: int, out: str | Path | None = None,
           prefix: str = "rollout", *, policy: str = RANDOM_POLICY,
           library: str | Path | None = None, argv: list[str] | None = None) -> Path:
    """Record `episodes` rollouts of a prey policy against `opponent`.

    Episode k is reset with seed `seed + k`. The prey plays either uniformly random actions
    from a generator seeded with `seed`, or a library's response policy greedily (a
    deterministic function of its observations); either way the same arguments give the same
    episodes.

    Args:
        opponent: the predators' policy (a registered name: `sim.opponents`).
        episodes: number of episodes (at least 1).
        seed: seed of the layouts, the predators' noise and the random prey's actions.
        out: the `.rrd` file; `default_record_path(opponent, seed, policy)` if None.
        prefix: entity-path prefix of the episodes in the file.
        policy: "random", or the name of a library policy (the opponent it answers).
        library: the policy library folder; `DEFAULT_LIBRARY` if None (unused for "random").
        argv: the command line, for the recording's provenance (it is stored when given).

    Returns:
        The file written.

    Raises:
        ValueError: on a bad argument or an unreadable library.
        FileNotFoundError: the library folder does not exist.
    """
    # Imported here so that `bayeslab --help` does not pay for rerun's import.
    from learning.provenance import provenance
    from viz.recording import EpisodeBuffer, Recorder, run_episode

    if episodes < 1:
        raise ValueError(f"--episodes must be at least 1, got {episodes}")
    registered_opponent(opponent)  # a one-line error for an unknown name
    path = _rrd_path(out if out is not None else default_record_path(opponent, seed, policy),
                     "--out")

    env = PredatorPreyEnv(opponent=opponent)
    # The library is read before the recorder starts: a bad one leaves no file behind.
    prey = _RandomPrey(seed) if policy == RANDOM_POLICY else _LibraryPrey(policy, library)
    buffer = EpisodeBuffer()
    start = time.perf_counter()
    with Recorder(path, prefix=prefix, config=env.config) as recorder:
        for k in tqdm(range(episodes), desc="record", unit="episode", leave=False,
                      disable=episodes < 10):
            prey.reset()
            run_episode(env, prey, seed=seed + k, buffer=buffer)
            recorder.write_episode(buffer)
        if argv is not None:
            recorder.send_provenance(provenance(library=prey.where,
                                                argv=argv, processes=1,
                                                wall_s=time.perf_counter() - start))
    return path


def _record(args: argparse.Namespace) -> int:
    load_opponent_plugins(args, args.opponent)
    path = record(args.opponent, args.episodes, args.seed, args.out, args.prefix,
                  policy=args.policy, library=args.library, argv=args.argv)
    prey = ("a uniformly random prey" if args.policy == RANDOM_POLICY
            else f"the prey's {args.policy} response policy")
    print(f"record: {args.episodes} episodes of {prey} against {args.opponent} "
          f"(seed {args.seed}) written to {path}")
    return 0


def _replay(args: argparse.Namespace) -> int:
    from viz.replay import replay

    replay(args.file)
    return 0


def add_record_parser(subparsers: argparse._SubParsersAction) -> None:
    """Add the `record` and `replay` sub-commands to an argparse sub-parser collection.

    Args:
        subparsers: what `ArgumentParser.add_subparsers()` returned.
    """
    rec = subparsers.add_parser(
        "record", help="record seeded rollouts into a rerun .rrd file (headless)",
        description="Record seeded rollouts of the world into a rerun .rrd file, without a "
                    "viewer. The prey plays a response policy of a trained library (greedily) "
                    "or, with --policy random, uniformly random actions seeded by --seed.")
    rec.add_argument("--opponent", default=OPPONENT_NAMES[0],
                     help="the predators' policy: one of the paper's four "
                          f"({', '.join(OPPONENT_NAMES)}) or of --opponent-plugin "
                          "(default: %(default)s)")
    add_opponent_plugin_argument(rec)
    rec.add_argument("--policy", default=RANDOM_POLICY,
                     help="the prey's policy: a library response policy, named after the "
                          "predator policy it answers, or random (default: %(default)s)")
    rec.add_argument("--library", metavar="PATH", default=None,
                     help="policy library folder (default: the shipped one, "
                          "learning/default_library)")
    rec.add_argument("--episodes", type=positive_int, default=5,
                     help="number of episodes (default: %(default)s)")
    rec.add_argument("--seed", type=seed_int, default=0,
                     help="seed of the layouts (episode k: seed + k), the predators' noise and "
                          "the random prey's actions (default: %(default)s)")
    rec.add_argument("--out", metavar="FILE.rrd", default=None,
                     help="the file to write (default: runs/record_OPPONENT[_POLICY]_seedSEED"
                          ".rrd)")
    rec.add_argument("--prefix", default="rollout",
                     help="entity-path prefix of the episodes in the file (default: %(default)s)")
    rec.set_defaults(run=_record)

    rep = subparsers.add_parser(
        "replay", help="open a .rrd recording in the rerun viewer",
        description="Check a .rrd recording and open it in the rerun viewer; without a display, "
                    "print how to open it and what it holds.")
    rep.add_argument("file", metavar="FILE.rrd", help="the recording")
    rep.set_defaults(run=_replay)


def add_evaluate_record_arguments(parser: argparse.ArgumentParser) -> None:
    """Add `--record FILE.rrd` and `--record-runs K` to the `evaluate` parser.

    Args:
        parser: the parser (or sub-parser) of the experiment command.
    """
    parser.add_argument("--record", metavar="FILE.rrd", default=None,
                        help="also record the experiment into this rerun file (needs "
                             "--workers 1)")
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
    path = _rrd_path(args.record, "--record")
    from viz.experiment_recording import ExperimentRecorder  # rerun only when recording

    return [ExperimentRecorder(path, record_runs=getattr(args, "record_runs", 1), **options)]
