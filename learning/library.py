"""The policy library Pi (with the opponent models X) as a folder on disk.

Layout::

    <library>/
        manifest.json            format_version, world constants, package versions, per pair:
                                 hyper-parameters, seeds, training curve summary, weights file
                                 and its SHA-256; plus free-form `extras` for later stages
        <opponent>.safetensors   one per pair: "policy.*" and "model.*" tensors

`save_library` writes into a temporary folder next to the target and renames it into place, so
the target path never holds a half-written library. `load_library` refuses (ValueError, one
line) a library of another format version, one trained in a world with other constants, and any
missing file, unreadable JSON, checksum mismatch or tensors that do not fit the networks. A
manifest's network sizes are checked against `MAX_LAYER_WIDTH` and against the shapes in the
weights file's header before any network is built, so a manifest cannot make loading allocate
more than its tensors hold.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

import torch
from safetensors import safe_open
from safetensors.torch import load_file, save_file

from learning.agent import Agent
from learning.config import TrainConfig
from learning.infra.files import atomic_path
from learning.networks import ActorCritic, ModelConfig, OpponentModel, build_models
from sim.config import DEFAULT_CONFIG, WorldConfig
from sim.opponents import OPPONENT_NAME

FORMAT_VERSION = 2
"""Version of the on-disk layout; `load_library` accepts only this one (2: the policies read
`learning.networks.PolicyFeatures`, so format 1's weights have another input width)."""

MANIFEST = "manifest.json"

DEFAULT_LIBRARY = Path(__file__).resolve().parent / "default_library"
"""The trained library shipped inside the package (docs/results.md says how it was made)."""

MAX_LAYER_WIDTH = 4096
"""The largest network size a library may give (each field of `ModelConfig`, and the hidden
width of the offline stage's small networks, `detection.offline.load_offline`): 32 times the
shipped library's widest layer (128). A pair with every size at this bound holds about 236
million weights (0.94 GB of float32), and its weights file must hold every one of them."""

SIZE_TENSORS = {
    "policy_hidden": ("policy.actor.0.weight", 0),
    "embed_dim": ("model.embed.0.weight", 0),
    "encoder_hidden": ("model.gru.weight_hh_l0", 1),
    "latent_dim": ("model.mean.weight", 0),
    "decoder_hidden": ("model.decoder.0.weight", 0),
}
"""For each `ModelConfig` size, a weights-file tensor and the axis whose length it is (every
tensor's whole shape is then checked by `check_tensor_shapes`)."""


@dataclass
class TrainedPair:
    """One response policy pi_i with its opponent model x_i, trained against tau_i."""

    opponent: str
    """Name of the predators' policy tau_i the pair was trained against."""
    policy: ActorCritic
    """The response policy pi_i (actor-critic on (o, z))."""
    model: OpponentModel
    """The opponent model x_i (the VAE)."""
    config: TrainConfig
    """The hyper-parameters it was trained with."""
    training: dict[str, Any] = field(default_factory=dict)
    """JSON-ready summary of the training run (curve, wall time, seeds)."""

    def agent(self, *, greedy: bool = True, seed: int = 0) -> Agent:
        """An `Agent` playing this pair (see `learning.agent.Agent` for the modes)."""
        return Agent(self.policy, self.model, greedy=greedy, seed=seed)

    def state_dict(self) -> dict[str, torch.Tensor]:
        """All weights, keyed "policy.*" and "model.*" (contiguous CPU copies)."""
        tensors = {f"policy.{k}": v for k, v in self.policy.state_dict().items()}
        tensors.update({f"model.{k}": v for k, v in self.model.state_dict().items()})
        return {k: v.detach().cpu().contiguous().clone() for k, v in tensors.items()}


@dataclass
class Library:
    """Pairs (pi_i, x_i) keyed by opponent name, two or more, in library order: the order of
    `names`, which is the index space of every type the detectors and results number."""

    pairs: dict[str, TrainedPair]
    """The trained pairs, keyed by the opponent they answer."""
    world: WorldConfig = DEFAULT_CONFIG
    """The world the pairs were trained in."""
    extras: dict[str, Any] = field(default_factory=dict)
    """JSON-ready data of later stages (e.g. detection's fitted Gaussians), kept on save/load."""

    def __getitem__(self, opponent: str) -> TrainedPair:
        try:
            return self.pairs[opponent]
        except KeyError:
            raise KeyError(f"no pair for opponent {opponent!r} in the library; it has: "
                           f"{', '.join(self.pairs)}") from None

    @property
    def names(self) -> list[str]:
        """Opponent names of the pairs, in library order."""
        return list(self.pairs)

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the library to the folder `path` atomically (see `save_library`)."""
        return save_library(self, path)


def package_versions() -> dict[str, str]:
    """Versions of Python and of the packages whose numbers end up in a library."""
    versions = {"python": platform.python_version()}
    for name in ("bayes-lab", "torch", "numpy", "safetensors", "pymunk", "gymnasium"):
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return versions


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def check_library_target(path: str | os.PathLike[str], *, overwrite: bool = True) -> Path:
    """Where `save_library` may write: a new path, an empty folder or (with `overwrite`) a
    library folder.

    Saving replaces the whole folder, so anything else at `path` (a file, a folder of other
    things) is refused rather than deleted, and so is a library without `overwrite`.

    Returns:
        `path`, resolved.

    Raises:
        ValueError: one line naming what is at `path`.
    """
    target = Path(path).resolve()
    here = Path.cwd().resolve()
    if target == here or target in here.parents:
        raise ValueError(f"{path} is the current folder or holds it: name a folder of its own "
                         "for the library (saving replaces the whole folder)")
    if target.exists() or target.is_symlink():
        if not target.is_dir():
            raise ValueError(f"{path} is a file, not a policy library folder; refusing to "
                             "replace it")
        if not (target / MANIFEST).is_file() and any(target.iterdir()):
            raise ValueError(f"{path} is a folder with no {MANIFEST} (not a policy library); "
                             "refusing to replace it")
        if (target / MANIFEST).is_file() and not overwrite:
            raise ValueError(f"{path} holds a policy library: give --overwrite to replace it, "
                             "or another folder")
    return target


def save_library(library: Library, path: str | os.PathLike[str]) -> Path:
    """Write a library folder atomically.

    Everything is written into a fresh temporary folder in the target's parent and then renamed
    to `path`. An existing library at `path` is first renamed aside and deleted only after the
    new one is in place; anything else at `path` is refused (`check_library_target`).

    Args:
        library: the pairs to store.
        path: the library folder to create or replace.

    Returns:
        The library folder.

    Raises:
        ValueError: `path` holds something other than a library or an empty folder.
    """
    target = check_library_target(path)
    with atomic_path(target, directory=True) as tmp:
        pairs = []
        for name, pair in library.pairs.items():
            filename = f"{name}.safetensors"
            # One metadata key: safetensors writes a dict's keys in no fixed order, and the
            # file's bytes (and the manifest's sha256) must not depend on the process.
            save_file(pair.state_dict(), str(tmp / filename),
                      metadata={"bayes-lab": json.dumps({"format_version": FORMAT_VERSION,
                                                         "opponent": name})})
            pairs.append({
                "opponent": name,
                "weights": filename,
                "sha256": _sha256(tmp / filename),
                "model_config": pair.config.model.to_dict(),
                "train_config": pair.config.to_dict(),
                "training": pair.training,
            })
        manifest = {
            "format_version": FORMAT_VERSION,
            "kind": "bayes-lab policy library",
            "world": library.world.to_dict(),
            "package_versions": package_versions(),
            "pairs": pairs,
            "extras": library.extras,
        }
        (tmp / MANIFEST).write_text(json.dumps(manifest, indent=2, allow_nan=False) + "\n")
    return target


def tensor_shapes(file: Path) -> dict[str, tuple[int, ...]]:
    """Every tensor's shape in a safetensors file, read from its header (no tensor is loaded).

    Raises:
        ValueError: one line naming the file, when it is no readable safetensors file.
    """
    try:
        with safe_open(str(file), framework="pt") as handle:
            keys = handle.keys()
            return {key: tuple(handle.get_slice(key).get_shape()) for key in keys}
    except Exception as error:
        raise ValueError(f"weights file {file.name} is unreadable: {error}") from None


def check_model_sizes(config: ModelConfig, shapes: dict[str, tuple[int, ...]],
                      file: str) -> None:
    """Check a manifest's network sizes before any network is built: each an integer from 1 to
    `MAX_LAYER_WIDTH`, and each the length of its tensor's axis in the weights file
    (`SIZE_TENSORS`).

    Raises:
        ValueError: one line naming the weights file and the size.
    """
    for size, (key, axis) in SIZE_TENSORS.items():
        value = getattr(config, size)
        if type(value) is not int or not 1 <= value <= MAX_LAYER_WIDTH:
            raise ValueError(f"weights file {file}: model_config.{size} must be an integer from "
                             f"1 to {MAX_LAYER_WIDTH}, got {value!r}")
        shape = shapes.get(key)
        if shape is None or len(shape) <= axis or shape[axis] != value:
            found = "no such tensor" if shape is None else f"shape {list(shape)}"
            raise ValueError(f"weights file {file} does not fit the networks: "
                             f"model_config.{size} is {value}, but its tensor {key} has "
                             f"{found}")


def network_shapes(config: ModelConfig, world: WorldConfig) -> dict[str, tuple[int, ...]]:
    """The shape of every tensor of a pair's weights file at `config`'s sizes, keyed as
    `TrainedPair.state_dict`. The networks are built on PyTorch's meta device: shapes only, no
    storage, and no draw from any generator."""
    with torch.device("meta"):
        modules = {"policy": ActorCritic(config, world), "model": OpponentModel(config, world)}
    return {f"{prefix}.{key}": tuple(value.shape) for prefix, module in modules.items()
            for key, value in module.state_dict().items()}


def check_tensor_shapes(expected: dict[str, tuple[int, ...]],
                        shapes: dict[str, tuple[int, ...]], file: str) -> None:
    """Check a weights file's tensors (`tensor_shapes`) against `network_shapes`: the same
    names, each of the same shape.

    Raises:
        ValueError: one line naming the weights file and the first tensor that differs.
    """
    for key, shape in expected.items():
        found = shapes.get(key)
        if found != shape:
            held = "is missing" if found is None else f"has shape {list(found)}"
            raise ValueError(f"weights file {file} does not fit the networks: tensor {key} "
                             f"{held}, the manifest's sizes give {list(shape)}")
    unexpected = sorted(set(shapes) - set(expected))
    if unexpected:
        raise ValueError(f"weights file {file} holds unexpected tensors, first "
                         f"{unexpected[0]} ({len(unexpected)} in all)")


def _pair_config(entry: dict[str, Any], shapes: dict[str, tuple[int, ...]], file: str,
                 world: WorldConfig) -> TrainConfig:
    """The pair's training config, once its network sizes are checked against `shapes`."""
    config = TrainConfig.from_dict(entry["train_config"])
    if config.model != ModelConfig(**entry["model_config"]):
        raise ValueError(f"pair {entry['opponent']!r}: model_config disagrees with train_config")
    check_model_sizes(config.model, shapes, file)
    check_tensor_shapes(network_shapes(config.model, world), shapes, file)
    return config


def _load_pair(folder: Path, entry: dict[str, Any], world: WorldConfig) -> TrainedPair:
    name = entry["opponent"]
    if not isinstance(name, str) or not OPPONENT_NAME.fullmatch(name):
        raise ValueError(f"opponent name {name!r} is not a policy's name")
    if Path(entry["weights"]).name != entry["weights"]:
        raise ValueError(f"weights file {entry['weights']!r} is not a plain file name")
    file = folder / entry["weights"]
    if not file.is_file():
        raise ValueError(f"missing weights file {file.name}")
    if _sha256(file) != entry["sha256"]:
        raise ValueError(f"weights file {file.name} is corrupt (SHA-256 mismatch)")
    config = _pair_config(entry, tensor_shapes(file), file.name, world)
    try:
        tensors = load_file(str(file))
    except Exception as error:
        raise ValueError(f"weights file {file.name} is unreadable: {error}") from None
    policy, model = build_models(config.model, world)
    for prefix, module in (("policy.", policy), ("model.", model)):
        part = {k[len(prefix):]: v for k, v in tensors.items() if k.startswith(prefix)}
        try:
            module.load_state_dict(part, strict=True)
        except RuntimeError as error:
            first = str(error).strip().splitlines()[0]
            raise ValueError(f"weights file {file.name} does not fit the networks: "
                             f"{first}") from None
    return TrainedPair(name, policy.eval(), model.eval(), config, dict(entry.get("training", {})))


def load_library(path: str | os.PathLike[str], world: WorldConfig = DEFAULT_CONFIG) -> Library:
    """Read a library folder written by `save_library`.

    Args:
        path: the library folder.
        world: the running world's constants; the library's must be equal.

    Returns:
        The library, its networks in eval mode.

    Raises:
        ValueError: one line saying what is wrong (missing folder or file, bad JSON, other
            format version, other world constants, corrupt or mismatched tensors, a network
            size beyond `MAX_LAYER_WIDTH` or unlike its tensors', two pairs of one opponent or
            of one weights file).
    """
    folder = Path(path)
    where = f"policy library {folder}"
    manifest_file = folder / MANIFEST
    if not manifest_file.is_file():
        raise ValueError(f"{where}: no {MANIFEST} (not a policy library)")
    try:
        manifest = json.loads(manifest_file.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise ValueError(f"{where}: {MANIFEST} is not valid JSON ({error})") from None
    if not isinstance(manifest, dict):
        raise ValueError(f"{where}: {MANIFEST} is not a JSON object")
    version = manifest.get("format_version")
    if version != FORMAT_VERSION:
        raise ValueError(f"{where}: format_version {version!r}, this code reads "
                         f"{FORMAT_VERSION}")
    stored_world = manifest.get("world")
    running_world = world.to_dict()
    if stored_world != running_world:
        if not isinstance(stored_world, dict):
            raise ValueError(f"{where}: manifest has no world constants")
        diffs = [f"{k} {stored_world.get(k)!r} != {running_world.get(k)!r}"
                 for k in sorted(set(stored_world) | set(running_world))
                 if stored_world.get(k) != running_world.get(k)]
        raise ValueError(f"{where}: trained in a different world (library vs running: "
                         f"{'; '.join(diffs)})")
    pairs: dict[str, TrainedPair] = {}
    files: set[str] = set()  # each pair's networks are as large as its own file's tensors
    try:
        for entry in manifest["pairs"]:
            if entry["weights"] in files:
                raise ValueError(f"two pairs share weights file {entry['weights']!r}")
            files.add(entry["weights"])
            pair = _load_pair(folder, entry, world)
            if pair.opponent in pairs:
                raise ValueError(f"two pairs for opponent {pair.opponent!r}")
            pairs[pair.opponent] = pair
        extras = manifest.get("extras", {})
        if not isinstance(extras, dict):
            raise ValueError("extras is not a JSON object")
    except ValueError as error:
        raise ValueError(f"{where}: {error}") from None
    except (KeyError, TypeError, AttributeError) as error:
        raise ValueError(f"{where}: malformed manifest ({type(error).__name__}: "
                         f"{error})") from None
    return Library(pairs, world, extras)
