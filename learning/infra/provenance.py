"""Where a result came from: the sidecar `provenance.json` a command writes beside its outputs.

Kept out of results.json and offline.json on purpose: those depend on the seed and the inputs
alone ("same seed, same bytes"), while a wall time, a path or a commit changes from one
invocation to the next.
"""

from __future__ import annotations

import hashlib
import os
import platform
import shlex
import subprocess
from pathlib import Path
from typing import Any

from learning.library import MANIFEST, package_versions

PROJECT = Path(__file__).resolve().parents[2]


def library_digest(folder: Path) -> str:
    """sha256 of the library's manifest, which holds the sha256 of every weight file (and
    `load_library` refuses weights that do not match it): two libraries with the same digest
    hold the same bytes."""
    return hashlib.sha256((folder / MANIFEST).read_bytes()).hexdigest()


def git_commit(folder: Path = PROJECT) -> dict[str, Any] | None:
    """The git commit of the checkout the code runs from, and whether it had uncommitted
    changes; None outside a git checkout (an installed package) or without git."""
    if not (folder / ".git").exists():
        return None
    try:
        def git(*args: str) -> str:
            return subprocess.run(["git", "-C", str(folder), *args], capture_output=True,
                                  text=True, check=True, timeout=10).stdout.strip()
        return {"commit": git("rev-parse", "HEAD"), "dirty": bool(git("status", "--porcelain"))}
    except (OSError, subprocess.SubprocessError):
        return None


def provenance(*, library: Path | None, wall_s: float, processes: int,
               argv: list[str]) -> dict[str, Any]:
    """The JSON-ready provenance of one command: its command line, the library's path and
    digest (None for a command that reads none), the package versions, the git commit, the
    wall time and the processes used."""
    return {
        "command": shlex.join(["bayeslab", *argv]),
        "cwd": os.getcwd(),
        "library": None if library is None else {"path": str(library.resolve()),
                                                 "sha256": library_digest(library)},
        "package_versions": package_versions(),
        "platform": platform.platform(),
        "git": git_commit(),
        "wall_s": round(wall_s, 1),
        "processes": processes,
    }
