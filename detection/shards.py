"""Shards of the online experiment: the unit of work, kept on disk so that a killed run resumes.

A shard is a block of `detection.experiment.blocks` (an interval, or the one block of
`switch_steps`), a range of its runs and a part of its detectors (all of them, unless
`auto_plan` cuts them). Its measures (`detection.experiment.play_runs`) are
a function of the config, the library and the runs alone, so shards played in any processes,
on any machines and in any order, put together in run and detector order, give the results of
one process bit for bit. A finished shard is written atomically into a folder (`ShardStore`, the
`shards/` of evaluate's `--out`) with the digest of the config, library and code it belongs to
(`digest`); a rerun of the same command reuses it and plays only the rest. A shard of another
digest (another config or library, or code edited since: the project's own or a plugin's) is
played again, never merged.
"""

from __future__ import annotations

import functools
import hashlib
import io
import json
import math
import re
import sys
import zipfile
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from learning.infra.files import atomic_write, remove_made
from learning.library import Library

FORMAT = 1
"""Version of the shard files; a change makes old shards stale."""

MAX_AUTO_SHARD_RUNS = 500
"""The most runs `auto_shard_runs` puts in a shard (a killed run loses at most that much of an
interval). Smaller shards cost more than they should (the experiment's work outside the
physics is paid per batch and shard: 40 runs of the paper's eight detectors took 24.5 s as one
shard, 30.6 s as shards of 20 runs, 48.8 s as shards of 10; 120 runs of 5 episodes 18.0 s as
one, 26.2 s as three), and the paper's scale in shards of 100 runs played 12 of its 20 shards
in 31 minutes, where one shard an interval plays all of it in less: so the paper's scale keeps
one shard an interval."""

SPLIT_DETECTORS_BELOW = 100
"""`auto_plan` cuts a block by its detectors rather than into shards of fewer runs than this.
A shard pays a part of its cost at every step whatever its runs (the step-level detectors'
Python and network calls, the agents' calls): cutting the runs pays it again in every shard,
cutting the detectors shares it out. One interval of 40 runs of every detector, on 2 workers
of a 2-core machine (seed 9421): 101.0 s as two shards of 20 runs, 90.7 s as its two detector
parts of 40 runs; the whole in one process 145.5 s. At a few hundred runs the fixed part is a
small share of a shard, so cutting the runs costs little more, and the parts' unequal costs
would: 500 runs on 2 workers is two shards of 250 runs."""


@dataclass(frozen=True)
class Shard:
    """Runs `start` to `stop - 1` of one block of the experiment."""

    key: str
    """The block's key in results.json ("10", or "150 steps")."""
    interval: int
    """The block's `interval` argument of `detection.experiment.play_runs`."""
    start: int
    stop: int
    part: int = 0
    """Which part of the block's detectors it plays (`plan`'s `parts`)."""
    detectors: tuple[str, ...] = ()
    """The detectors it plays, in the config's order; () for all of them."""

    @property
    def runs(self) -> range:
        return range(self.start, self.stop)

    @property
    def file_name(self) -> str:
        part = f"-part-{self.part}" if self.detectors else ""
        return (f"block-{self.key.replace(' ', '-')}-runs-{self.start:06d}-{self.stop:06d}"
                f"{part}.npz")


def auto_shard_runs(runs: int, blocks: int, workers: int,
                    most: int = MAX_AUTO_SHARD_RUNS) -> int:
    """Runs per shard for `workers` processes: the fewest shards per block (the largest
    batches) that give every worker the same number of shards, of at most `most` runs.

    k shards per block, k * blocks a multiple of workers: 500 runs, one interval, 2 workers
    gives k = 2 (shards of 250 runs, 1 a worker); 4 intervals give k = 1 (2 a worker), as
    100 runs at 4 intervals with `most` = 50 give k = 2 (shards of 50 runs).
    """
    step = workers // math.gcd(workers, blocks)  # k must be a multiple of this
    k = step
    while math.ceil(runs / k) > most and k < runs:
        k += step
    return max(1, math.ceil(runs / k))


def auto_plan(runs: int, blocks: int, workers: int,
              parts: Sequence[tuple[str, ...]]) -> tuple[int, list[tuple[str, ...]]]:
    """(runs per shard, the parts of the detectors) for `workers` processes.

    A block's runs are cut as `auto_shard_runs` cuts them, unless that gives shards of fewer
    than `SPLIT_DETECTORS_BELOW` runs: then the block is cut into the detector `parts` first
    (if there are two or more), and their runs only as far as the workers still need.
    """
    shard_runs = auto_shard_runs(runs, blocks, workers)
    if len(parts) > 1 and shard_runs < min(runs, SPLIT_DETECTORS_BELOW):
        return auto_shard_runs(runs, blocks * len(parts), workers), list(parts)
    return shard_runs, [()]


def plan(blocks: list[tuple[str, int]], runs: int, shard_runs: int,
         parts: Sequence[tuple[str, ...]] = ((),)) -> list[Shard]:
    """Every block's runs cut into shards of `shard_runs` runs (the last one of a block may be
    shorter), for each of the detector `parts` (`()`: all the detectors), block after block."""
    if shard_runs < 1:
        raise ValueError(f"shard_runs must be at least 1, got {shard_runs}")
    per_block = math.ceil(runs / shard_runs)
    return [Shard(key, interval, k * shard_runs, min(runs, (k + 1) * shard_runs), p, names)
            for key, interval in blocks for p, names in enumerate(parts)
            for k in range(per_block)]


def digest(library: Library, config: object) -> str:
    """sha256 of what a shard's measures are a function of: the shard format, the experiment's
    config (a dataclass), the library's content (`library_fingerprint`) and the code that
    plays it (`code_fingerprint` of the config's plugins)."""
    text = json.dumps({"format": FORMAT, "config": config.to_dict()}, sort_keys=True)
    plugins = (*getattr(config, "plugins", ()), *getattr(config, "opponent_plugins", ()))
    return hashlib.sha256((text + library_fingerprint(library)
                           + code_fingerprint(plugins)).encode()).hexdigest()


PLAYING_PACKAGES = ("sim", "learning", "detection")
"""The project's packages whose code plays a shard (`code_fingerprint`)."""


def code_fingerprint(plugins: Sequence[str] = ()) -> str:
    """sha256 of the sources that play a shard: every Python and C file of the
    `PLAYING_PACKAGES`, and the file of every plugin module named (loaded: `sim.plugins`).
    An edit to any of them makes the shards of a killed run stale."""
    h = hashlib.sha256(tree_fingerprint(Path(__file__).resolve().parents[1]).encode())
    for plugin in plugins:
        h.update(f"{plugin}\0".encode() + _plugin_file(plugin).read_bytes())
    return h.hexdigest()


def _plugin_file(plugin: str) -> Path:
    """The source file of a plugin: the file named, or the module's."""
    if plugin.endswith(".py"):
        return Path(plugin).resolve()
    module = sys.modules.get(plugin)
    if module is None or not getattr(module, "__file__", None):
        raise ValueError(f"plugin {plugin!r} is not loaded: its code cannot be fingerprinted")
    return Path(module.__file__)


@functools.cache
def tree_fingerprint(root: Path) -> str:
    """sha256 of the Python and C files of the `PLAYING_PACKAGES` under `root`, and the
    networks that play with them (`sim.pool`'s trained teams, .npz), each with its path (read
    once per process)."""
    h = hashlib.sha256()
    for package in PLAYING_PACKAGES:
        for path in sorted((root / package).rglob("*")):
            if path.suffix in (".py", ".c", ".npz") and path.is_file():
                h.update(f"{path.relative_to(root).as_posix()}\0".encode() + path.read_bytes())
    return h.hexdigest()


def library_fingerprint(library: Library) -> str:
    """sha256 of a library's content in memory: its types in order, world, every weight's
    bytes and its extras (the offline models among them)."""
    h = hashlib.sha256(json.dumps({"names": library.names, "world": asdict(library.world),
                                   "extras": library.extras}, sort_keys=True).encode())
    for name in library.names:
        for key, tensor in library[name].state_dict().items():
            h.update(f"{name}/{key}/{tuple(tensor.shape)}/{tensor.dtype}".encode())
            h.update(tensor.numpy().tobytes())
    return h.hexdigest()


class ShardStore:
    """Finished shards in `folder`, each file tagged with the digest of its config and library.

    Args:
        folder: where the shards are written (made on the first save).
        digest: the digest of this run's config and library (`digest`).
        fresh: ignore the shards already there (they are replaced as this run finishes its
            own).
        say: receives one line for every shard that is there but not reused, and why.
    """

    def __init__(self, folder: Path, digest: str, *, fresh: bool = False,
                 say: Callable[[str], None] = lambda line: None) -> None:
        self.folder, self.digest, self.fresh, self.say = Path(folder), digest, fresh, say
        self.reused = 0
        """Shards `load` gave back."""

    def load(self, shard: Shard) -> dict[str, np.ndarray] | None:
        """The measures of `shard` if this run may reuse them, else None."""
        path = self.folder / shard.file_name
        if self.fresh or not path.is_file():
            return None
        read = _read(path)
        if read is None:
            self.say(f"{path} is not a readable shard: computed again")
            return None
        meta, measures = read
        if meta.get("digest") != self.digest or meta.get("shard") != _shard_meta(shard):
            self.say(f"{path} belongs to another config, library or code: computed again")
            return None
        self.reused += 1
        return measures

    def check(self) -> None:
        """Refuse, in one ValueError line, a folder whose content this run would destroy or
        mix with its own: a file that is not a shard, or (without `fresh`) a finished shard
        of another digest, the resume state of a killed run of another config, library or
        code. What remains is this run's to replace and, once it is whole, to `clear`."""
        if not self.folder.exists():
            return
        if not self.folder.is_dir():
            raise ValueError(f"{self.folder} is a file, not a folder of shards")
        names = sorted(p.name for p in self.folder.iterdir())
        other = next((n for n in names if not _SHARD_FILE.fullmatch(n)), None)
        if other is not None:
            raise ValueError(f"{self.folder} holds {other}, which is not a shard of bayeslab "
                             "evaluate: move it, or choose another --out")
        foreign = [n for n in names if not self.fresh and n.endswith(".npz")
                   and _digest_of(self.folder / n) not in (None, self.digest)]
        if foreign:
            raise ValueError(f"{self.folder} holds {len(foreign)} finished shard(s) of another "
                             "config, library or code (a killed run's, resumed by its own "
                             "command): give --fresh to discard them, or choose another --out")

    def clear(self) -> None:
        """Remove the shards (and the temporaries of killed writers) once the run is whole,
        then the folder if that left it empty (`check` made sure they are this run's)."""
        if self.folder.is_dir():
            remove_made(self.folder, [p.name for p in self.folder.iterdir()
                                      if _SHARD_FILE.fullmatch(p.name)])

    def save(self, shard: Shard, measures: dict[str, np.ndarray]) -> Path:
        """Write `shard`'s measures atomically (a temporary file, then a rename)."""
        self.folder.mkdir(parents=True, exist_ok=True)
        meta = json.dumps({"digest": self.digest, "shard": _shard_meta(shard)})
        buffer = io.BytesIO()
        np.savez_compressed(buffer, meta=np.array(meta), **measures)
        return atomic_write(self.folder / shard.file_name, buffer.getvalue())


_SHARD_FILE = re.compile(r"block-.+-runs-\d{6}-\d{6}(-part-\d+)?\.npz|\.block-.+\.npz\.tmp-.+")
"""The names a `ShardStore` writes: shards (`Shard.file_name`) and their temporaries."""


def _shard_meta(shard: Shard) -> dict:
    """The shard as its file's meta holds it (JSON: its detectors a list)."""
    return json.loads(json.dumps(asdict(shard)))


def _read(path: Path, *, measures: bool = True) -> tuple[dict, dict[str, np.ndarray]] | None:
    """A shard file's meta (its digest and shard) and, with `measures`, its arrays; None for
    a file that cannot be read as one."""
    try:
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            arrays = {k: data[k] for k in data.files if k != "meta"} if measures else {}
    except (OSError, ValueError, KeyError, zipfile.BadZipFile):
        return None
    return (meta, arrays) if isinstance(meta, dict) else None


def _digest_of(path: Path) -> str | None:
    """The digest a shard file was saved with; None for one that cannot be read."""
    read = _read(path, measures=False)
    return None if read is None else read[0].get("digest")
