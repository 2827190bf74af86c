"""The `record` and `replay` sub-commands, for the `bayeslab` command to mount.

`add_record_parser(subparsers)` adds both; each sets `run`, a function of the parsed arguments
that returns the exit status and raises ValueError / FileNotFoundError on bad input (the
`bayeslab` command turns those into one stderr line and exit status 2).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

from sim import OPPONENT_NAMES, PredatorPreyEnv
from sim.actions import N_ACTIONS


def default_record_path(opponent: str, seed: int) -> Path:
    """Where `record` writes when `--out` is not given."""
    return Path("runs") / f"record_{opponent}_seed{seed}.rrd"


def record(opponent: str, episodes: int, seed: int, out: str | Path | None = None,
           prefix: str = "rollout") -> Path:
    """Record `episodes` rollouts of a uniformly random prey against `opponent`.

    Episode k is reset with seed `seed + k`; the prey's actions come from a generator seeded
    with `seed`, so the same arguments give the same episodes.

    Args:
        opponent: the predators' policy (one of `sim.OPPONENT_NAMES`).
        episodes: number of episodes (at least 1).
        seed: seed of the layouts, the predators' noise and the prey's actions.
        out: the `.rrd` file; `default_record_path(opponent, seed)` if None.
        prefix: entity-path prefix of the episodes in the file.

    Returns:
        The file written.

    Raises:
        ValueError: on a bad argument.
    """
    # Imported here so that `bayeslab --help` does not pay for rerun's import.
    from viz.recording import EpisodeBuffer, Recorder, run_episode

    if episodes < 1:
        raise ValueError(f"--episodes must be at least 1, got {episodes}")
    if opponent not in OPPONENT_NAMES:
        raise ValueError(f"unknown opponent {opponent!r}; expected one of "
                         f"{', '.join(OPPONENT_NAMES)}")
    path = Path(out) if out is not None else default_record_path(opponent, seed)
    if path.suffix != ".rrd":
        raise ValueError(f"--out must name an .rrd file, got {path}")
    if path.is_dir():
        raise ValueError(f"--out names a folder: {path}")

    env = PredatorPreyEnv(opponent=opponent)
    rng = np.random.default_rng(seed)

    def policy(obs: np.ndarray) -> int:  # uniformly random, until trained policies exist
        return int(rng.integers(N_ACTIONS))

    buffer = EpisodeBuffer()
    with Recorder(path, prefix=prefix, config=env.config) as recorder:
        for k in tqdm(range(episodes), desc="record", unit="episode", leave=False,
                      disable=episodes < 10):
            run_episode(env, policy, seed=seed + k, buffer=buffer)
            recorder.write_episode(buffer)
    return path


def _record(args: argparse.Namespace) -> int:
    path = record(args.opponent, args.episodes, args.seed, args.out, args.prefix)
    print(f"record: {args.episodes} episodes of a uniformly random prey against "
          f"{args.opponent} (seed {args.seed}) written to {path}")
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
                    "viewer. For now the prey plays a uniformly random policy seeded by --seed; "
                    "a trained response policy will replace it.")
    rec.add_argument("--opponent", choices=OPPONENT_NAMES, default=OPPONENT_NAMES[0],
                     help="the predators' policy (default: %(default)s)")
    rec.add_argument("--episodes", type=int, default=5,
                     help="number of episodes (default: %(default)s)")
    rec.add_argument("--seed", type=int, default=0,
                     help="seed of the layouts (episode k: seed + k), the predators' noise and "
                          "the random prey's actions (default: %(default)s)")
    rec.add_argument("--out", metavar="FILE.rrd", default=None,
                     help="the file to write (default: runs/record_OPPONENT_seedSEED.rrd)")
    rec.add_argument("--prefix", default="rollout",
                     help="entity-path prefix of the episodes in the file (default: %(default)s)")
    rec.set_defaults(run=_record)

    rep = subparsers.add_parser(
        "replay", help="open a .rrd recording in the rerun viewer",
        description="Check a .rrd recording and open it in the rerun viewer; without a display, "
                    "print how to open it and what it holds.")
    rep.add_argument("file", metavar="FILE.rrd", help="the recording")
    rep.set_defaults(run=_replay)


def main(argv: list[str] | None = None) -> int:
    """Stand-alone entry point (`python -m viz.cli record ...`), with `bayeslab`'s error rule."""
    parser = argparse.ArgumentParser(prog="python -m viz.cli", description=__doc__)
    add_record_parser(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    try:
        return args.run(args)
    except (ValueError, FileNotFoundError) as error:
        print(f"{parser.prog}: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
