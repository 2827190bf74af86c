"""Recording a prey policy's seeded rollouts into a rerun .rrd file (`bayeslab record`).

`record(opponent, episodes, seed, out, policy=..., library=...)` plays a uniformly random prey
or a library's response policy against a predator policy and writes the episodes; `rrd_path`
checks a path given for a recording.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from sim import PredatorPreyEnv
from sim.actions import N_ACTIONS
from sim.opponents import opponent as registered_opponent

RANDOM_POLICY = "random"
"""`--policy` value of the uniformly random prey (no library needed)."""


def default_record_path(opponent: str, seed: int, policy: str = RANDOM_POLICY) -> Path:
    """Where `record` writes when `--out` is not given."""
    played = "" if policy == RANDOM_POLICY else f"_{policy}"
    return Path("runs") / f"record_{opponent}{played}_seed{seed}.rrd"


def rrd_path(path: str | Path, option: str) -> Path:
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
    from learning.infra.provenance import provenance
    from viz.recording import EpisodeBuffer, Recorder, run_episode

    if episodes < 1:
        raise ValueError(f"--episodes must be at least 1, got {episodes}")
    registered_opponent(opponent)  # a one-line error for an unknown name
    path = rrd_path(out if out is not None else default_record_path(opponent, seed, policy),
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
