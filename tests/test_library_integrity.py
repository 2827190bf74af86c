"""An untrusted library is checked before anything is built at the sizes it gives: network sizes
against the weights files' headers and `MAX_LAYER_WIDTH`, offline models against its types."""

import copy
import hashlib
import json
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file, save_file

import bayeslab
import detection.sighting_networks
import learning.library
from detection.offline import load_offline
from detection.sighting_networks import SightingModels
from detection.signal_models import OfflineModels
from learning.config import TrainConfig
from learning.library import (
    DEFAULT_LIBRARY,
    MAX_LAYER_WIDTH,
    Library,
    TrainedPair,
    load_library,
    network_shapes,
    save_library,
)
from learning.networks import ModelConfig, build_models
from sim.config import DEFAULT_CONFIG

TINY_MODEL = ModelConfig(policy_hidden=16, embed_dim=8, encoder_hidden=8, latent_dim=4,
                         decoder_hidden=16)
SIZES = [f.name for f in fields(ModelConfig)]


def _pair(opponent: str, seed: int) -> TrainedPair:
    config = TrainConfig(opponent=opponent, seed=seed, model=TINY_MODEL)
    policy, model = build_models(TINY_MODEL, seed=seed)
    return TrainedPair(opponent, policy.eval(), model.eval(), config)


@pytest.fixture
def tiny(tmp_path) -> Path:
    """A two-pair library of tiny untrained networks, on disk."""
    pairs = {name: _pair(name, seed) for seed, name in enumerate(("vertical", "clockwise"))}
    return save_library(Library(pairs), tmp_path / "tiny")


@pytest.fixture
def no_networks(monkeypatch):
    """Building any network of a pair, on any device, fails the test."""
    def refuse(*args, **kwargs):
        raise AssertionError("a network was built")
    for name in ("build_models", "ActorCritic", "OpponentModel"):
        monkeypatch.setattr(learning.library, name, refuse)


def _edit_manifest(path: Path, edit) -> None:
    manifest = json.loads((path / "manifest.json").read_text())
    edit(manifest)
    (path / "manifest.json").write_text(json.dumps(manifest))


def _set_size(path: Path, size: str, value) -> None:
    def edit(manifest):
        pair = manifest["pairs"][0]
        pair["model_config"][size] = value
        pair["train_config"]["model"][size] = value
    _edit_manifest(path, edit)


def _rewrite_weights(path: Path, edit) -> None:
    """Edit the first pair's tensors and store the file's new checksum in the manifest."""
    file = path / "vertical.safetensors"
    tensors = load_file(str(file))
    edit(tensors)
    save_file(tensors, str(file))
    digest = hashlib.sha256(file.read_bytes()).hexdigest()
    _edit_manifest(path, lambda m: m["pairs"][0].update(sha256=digest))


def _refused(path: Path, match: str) -> str:
    with pytest.raises(ValueError, match=match) as info:
        load_library(path)
    message = str(info.value)
    assert "\n" not in message and message.startswith(f"policy library {path}: ")
    return message


# --------------------------------------------------------------------------- network sizes


@pytest.mark.parametrize("size", SIZES)
@pytest.mark.parametrize("value", [10**9, MAX_LAYER_WIDTH + 1, 0, -3, 2.5, "16", True])
def test_an_out_of_bound_size_is_refused_before_any_network_is_built(tiny, no_networks, size,
                                                                     value):
    _set_size(tiny, size, value)
    message = _refused(tiny, rf"weights file vertical\.safetensors: model_config\.{size} must be "
                             rf"an integer from 1 to {MAX_LAYER_WIDTH}, got")
    assert message.endswith(f"got {value!r}")


@pytest.mark.parametrize("size", SIZES)
def test_a_size_unlike_its_tensor_is_refused_before_any_network_is_built(tiny, no_networks,
                                                                         size):
    _set_size(tiny, size, MAX_LAYER_WIDTH)  # in bounds, but far wider than the file's tensors
    _refused(tiny, rf"weights file vertical\.safetensors does not fit the networks: "
                   rf"model_config\.{size} is {MAX_LAYER_WIDTH}, but its tensor \S+ has shape")


def test_the_manifest_and_train_config_sizes_must_agree(tiny, no_networks):
    _edit_manifest(tiny, lambda m: m["pairs"][0]["model_config"].update(policy_hidden=10**9))
    _refused(tiny, "pair 'vertical': model_config disagrees with train_config")


def test_any_tensor_of_another_shape_is_refused_before_any_network_is_built(tiny, monkeypatch):
    monkeypatch.setattr(learning.library, "build_models", lambda *a, **k: pytest.fail("built"))
    _rewrite_weights(tiny, lambda t: t.update({"policy.critic.2.weight": torch.zeros(16, 17)}))
    _refused(tiny, r"weights file vertical\.safetensors does not fit the networks: tensor "
                   r"policy\.critic\.2\.weight has shape \[16, 17\], the manifest's sizes give "
                   r"\[16, 16\]$")


def test_a_missing_tensor_is_refused(tiny):
    _rewrite_weights(tiny, lambda t: t.pop("model.obs_head.bias"))
    _refused(tiny, r"tensor model\.obs_head\.bias is missing")


def test_an_extra_tensor_is_refused(tiny):
    _rewrite_weights(tiny, lambda t: t.update({"policy.extra": torch.zeros(10**3)}))
    _refused(tiny, r"vertical\.safetensors holds unexpected tensors, first policy\.extra "
                   r"\(1 in all\)")


def test_two_pairs_may_not_share_a_weights_file(tiny, monkeypatch):
    built = []
    monkeypatch.setattr(learning.library, "build_models",
                        lambda *a, **k: built.append(a) or build_models(*a, **k))
    _edit_manifest(tiny, lambda m: m["pairs"][1].update(
        weights=m["pairs"][0]["weights"], sha256=m["pairs"][0]["sha256"]))
    _refused(tiny, "two pairs share weights file 'vertical.safetensors'")
    assert len(built) == 1  # the first pair's; the second is refused before it is built


def test_network_shapes_are_the_built_networks_and_draw_nothing():
    before = torch.random.get_rng_state()
    shapes = network_shapes(ModelConfig(), DEFAULT_CONFIG)
    assert torch.equal(before, torch.random.get_rng_state())
    policy, model = build_models(ModelConfig())
    built = {f"{prefix}.{k}": tuple(v.shape) for prefix, module in
             (("policy", policy), ("model", model)) for k, v in module.state_dict().items()}
    assert shapes == built


def test_the_cli_refuses_a_hostile_library_in_one_line(tiny, tmp_path, capsys):
    _set_size(tiny, "encoder_hidden", 10**7)
    argv = ["evaluate", "--runs", "1", "--episodes", "2", "--intervals", "2", "--detectors",
            "oracle", "--workers", "1", "--library", str(tiny), "--out", str(tmp_path / "out")]
    assert bayeslab.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "model_config.encoder_hidden must be an integer" in err[0], err
    assert not (tmp_path / "out").exists()


# --------------------------------------------------------------------------- shipped library


@pytest.fixture(scope="module")
def shipped() -> Library:
    return load_library(DEFAULT_LIBRARY)


def test_the_shipped_library_loads_its_weights_bit_for_bit(shipped):
    for name, pair in shipped.pairs.items():
        stored = load_file(str(DEFAULT_LIBRARY / f"{name}.safetensors"))
        mine = pair.state_dict()
        assert mine.keys() == stored.keys()
        assert all(torch.equal(mine[k], stored[k]) for k in stored)


def test_the_shipped_offline_models_load_unchanged(shipped):
    entry = shipped.extras["offline"]
    models, rho = load_offline(shipped)
    direct = OfflineModels.from_dict(entry["models"])
    assert np.array_equal(models.library_accuracy.mean, direct.library_accuracy.mean)
    assert np.array_equal(models.win_probability, direct.win_probability)
    features = np.random.default_rng(5).normal(size=(9, 4)).astype(np.float32)
    assert np.array_equal(rho.log_probs(features),
                          SightingModels.from_dict(entry["sightings"]).log_probs(features))


# --------------------------------------------------------------------------- offline models


def _with_offline(shipped: Library, edit, pairs: dict | None = None) -> Library:
    entry = copy.deepcopy(shipped.extras["offline"])
    edit(entry)
    return Library(dict(shipped.pairs) if pairs is None else pairs, shipped.world,
                   {"offline": entry})


def _offline_refused(library: Library, match: str) -> None:
    with pytest.raises(ValueError, match=match) as info:
        load_offline(library)
    message = str(info.value)
    assert "\n" not in message and message.startswith("the library's offline models are "
                                                      "malformed (")


def _drop_column(rows: list) -> None:
    for row in rows:
        row.pop()


OFFLINE_EDITS = {
    "a Gaussian's mean": (lambda e: _drop_column(e["models"]["performance"]["mean"]),
                          r"extras\.offline\.models\.performance\.mean has shape \(4, 3\), "
                          r"expected \(4, 4\)"),
    "Omega over every x": (lambda e: e["models"]["library_accuracy"].update(
                               std=e["models"]["accuracy"]["std"]),
                           r"models\.library_accuracy\.std has shape \(4, 4\), expected "
                           r"\(4, 4, 4\)"),
    "a table": (lambda e: e["models"]["win_probability"].append([0.5] * 4),
                r"models\.win_probability has shape \(5, 4\), expected \(4, 4\)"),
    "an optional table": (lambda e: e["models"].update(unseen_probability=[[0.5, 0.5]] * 4),
                          r"models\.unseen_probability has shape \(4, 2\)"),
    "ragged numbers": (lambda e: e["models"]["caught_reward"]["mean"][0].pop(),
                       r"models\.caught_reward\.mean is not an array of numbers"),
    "u_max": (lambda e: e["models"].update(u_max=[10.0]),
              r"models\.u_max has shape \(1,\), expected \(\)"),
    "one network too few": (lambda e: e["sightings"]["weights"].pop(),
                            r"extras\.offline\.sightings\.weights holds 3 networks, expected "
                            r"one per type \(4\)"),
    "hidden unlike the weights": (lambda e: e["sightings"].update(hidden=16),
                                  r"sightings\.weights\[0\]\['0\.weight'\] has shape \(32, 4\), "
                                  r"expected \(16, 4\)"),
    "a huge hidden": (lambda e: e["models"]["move_models"].update(hidden=10**6),
                      rf"models\.move_models\.hidden must be an integer from 1 to "
                      rf"{MAX_LAYER_WIDTH}, got 1000000"),
    "a weight of a move model": (lambda e: e["models"]["move_models"]["weights"][2].update(
                                     {"4.bias": [0.0] * 4}),
                                 r"move_models\.weights\[2\]\['4\.bias'\] has shape \(4,\), "
                                 r"expected \(5,\)"),
    "a network's keys": (lambda e: e["sightings"]["weights"][1].pop("2.bias"),
                         r"sightings\.weights\[1\] is not a network's weights"),
}


@pytest.mark.parametrize("edit", OFFLINE_EDITS, ids=list(OFFLINE_EDITS))
def test_offline_models_of_a_wrong_shape_are_refused_before_any_is_built(shipped, monkeypatch,
                                                                         edit):
    change, match = OFFLINE_EDITS[edit]
    library = _with_offline(shipped, change)
    monkeypatch.setattr(detection.sighting_networks, "_network",
                        lambda *a: pytest.fail("a network was built"))
    _offline_refused(library, match)


def test_offline_models_of_another_library_size_are_refused(shipped):
    three = {name: shipped[name] for name in shipped.names[:3]}
    _offline_refused(_with_offline(shipped, lambda e: None, pairs=three),
                     r"extras\.offline\.models\.performance\.mean has shape \(4, 4\), "
                     r"expected \(3, 3\)")
