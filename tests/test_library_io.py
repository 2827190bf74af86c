"""A library on disk: saved, loaded, byte-identical, and refused when corrupt."""

from __future__ import annotations

import json
import os
import stat
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from learning.library import FORMAT_VERSION, Library, TrainedPair, load_library, save_library
from learning.networks import (
    build_models,
)
from sim.config import DEFAULT_CONFIG
from tests.tiny import TINY, TINY_MODEL, rollout_actions, states_equal, tiny_pair


def _library() -> Library:
    return Library({"vertical": tiny_pair(0, "vertical"), "clockwise": tiny_pair(1, "clockwise")},
                   extras={"gaussians": {"P": [[1.0, 2.0]]}})


def test_library_save_load_round_trip(tmp_path):
    library = _library()
    path = save_library(library, tmp_path / "lib")
    manifest = json.loads((path / "manifest.json").read_text())
    assert manifest["format_version"] == FORMAT_VERSION
    assert manifest["world"] == DEFAULT_CONFIG.to_dict()
    assert {"torch", "numpy", "safetensors", "python"} <= set(manifest["package_versions"])
    assert [p["opponent"] for p in manifest["pairs"]] == ["vertical", "clockwise"]
    assert manifest["pairs"][0]["train_config"]["seed"] == 0

    loaded = load_library(path)
    assert loaded.names == library.names
    assert loaded.extras == library.extras
    for name in library.names:
        assert loaded[name].config == library[name].config
        assert loaded[name].training == library[name].training
        assert states_equal(loaded[name].state_dict(), library[name].state_dict())
        for greedy in (True, False):
            assert np.array_equal(rollout_actions(library[name].agent(greedy=greedy)),
                                  rollout_actions(loaded[name].agent(greedy=greedy)))

    # Saving over an existing library replaces it and leaves no temporary folders behind.
    smaller = Library({"vertical": library["vertical"]})
    smaller.save(path)
    assert load_library(path).names == ["vertical"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["lib"]
    assert sorted(p.name for p in path.iterdir()) == ["manifest.json", "vertical.safetensors"]


def test_library_saves_are_byte_identical_and_readable_by_others(tmp_path):
    library = _library()
    old_umask = os.umask(0o022)
    try:
        paths = [save_library(library, tmp_path / f"lib{k}") for k in range(4)]
    finally:
        os.umask(old_umask)
    files = sorted(p.name for p in paths[0].iterdir())
    for path in paths[1:]:
        assert sorted(p.name for p in path.iterdir()) == files
        for name in files:
            assert (path / name).read_bytes() == (paths[0] / name).read_bytes(), name
    assert stat.S_IMODE(paths[0].stat().st_mode) == 0o755
    assert {stat.S_IMODE((paths[0] / name).stat().st_mode) for name in files} == {0o644}


def test_saving_never_replaces_what_is_not_a_library(tmp_path):
    library = _library()
    file = tmp_path / "notes.txt"
    file.write_text("keep")
    folder = tmp_path / "work"
    folder.mkdir()
    (folder / "data.csv").write_text("keep")
    for target, what in ((file, "is a file"), (folder, "no manifest.json")):
        with pytest.raises(ValueError, match=what) as info:
            save_library(library, target)
        assert "\n" not in str(info.value)
    assert file.read_text() == "keep"
    assert [p.name for p in folder.iterdir()] == ["data.csv"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt", "work"]  # no leftovers
    (tmp_path / "empty").mkdir()
    assert load_library(save_library(library, tmp_path / "empty")).names == library.names


def _refused(path: Path, match: str, **kwargs) -> None:
    with pytest.raises(ValueError, match=match) as info:
        load_library(path, **kwargs)
    assert "\n" not in str(info.value)


def _edit_manifest(path: Path, edit) -> None:
    manifest = json.loads((path / "manifest.json").read_text())
    edit(manifest)
    (path / "manifest.json").write_text(json.dumps(manifest))


def test_library_refuses_corrupt_or_mismatched(tmp_path):
    good = save_library(_library(), tmp_path / "good")

    def fresh(name: str) -> Path:
        return save_library(_library(), tmp_path / name)

    _refused(tmp_path / "nowhere", "no manifest.json")
    _refused(good, "different world.*half_size", world=replace(DEFAULT_CONFIG, half_size=2.5))

    path = fresh("json")
    (path / "manifest.json").write_text("{not json")
    _refused(path, "not valid JSON")

    path = fresh("version")
    _edit_manifest(path, lambda m: m.update(format_version=99))
    _refused(path, "format_version 99")

    path = fresh("world")
    _edit_manifest(path, lambda m: m["world"].update(prey_speed=2.0))
    _refused(path, "different world.*prey_speed")

    path = fresh("missing")
    (path / "clockwise.safetensors").unlink()
    _refused(path, "missing weights file clockwise.safetensors")

    path = fresh("truncated")
    data = (path / "vertical.safetensors").read_bytes()
    (path / "vertical.safetensors").write_bytes(data[: len(data) // 2])
    _refused(path, "corrupt")

    path = fresh("garbage")  # unreadable tensors whose checksum was updated to match
    (path / "vertical.safetensors").write_bytes(b"\x00" * 64)
    import hashlib
    digest = hashlib.sha256(b"\x00" * 64).hexdigest()
    _edit_manifest(path, lambda m: m["pairs"][0].update(sha256=digest))
    _refused(path, "unreadable")

    path = fresh("shape")  # readable tensors of the wrong network
    other = replace(TINY, model=replace(TINY_MODEL, latent_dim=5))
    policy, model = build_models(other.model)
    save_library(Library({"vertical": TrainedPair("vertical", policy, model, other)}),
                 tmp_path / "other")
    (path / "vertical.safetensors").write_bytes(
        (tmp_path / "other" / "vertical.safetensors").read_bytes())
    digest = hashlib.sha256((path / "vertical.safetensors").read_bytes()).hexdigest()
    _edit_manifest(path, lambda m: m["pairs"][0].update(sha256=digest))
    _refused(path, "does not fit the networks")

    path = fresh("keys")
    _edit_manifest(path, lambda m: m["pairs"][0].pop("weights"))
    _refused(path, "malformed manifest")

    path = fresh("escape")
    _edit_manifest(path, lambda m: m["pairs"][0].update(weights="../good/vertical.safetensors"))
    _refused(path, "not a plain file name")

    path = fresh("opponent")  # any policy's name loads (a plugin's too); a path does not
    _edit_manifest(path, lambda m: m["pairs"][0].update(opponent="../diagonal"))
    _refused(path, "'../diagonal' is not a policy's name")

    assert load_library(good).names == ["vertical", "clockwise"]
