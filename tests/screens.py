"""Running a research screen (`research/`) from a test: the script loaded as a module, from its
folder as `python research/NAME.py` runs it, with the command line given."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

RESEARCH = Path(__file__).resolve().parents[1] / "research"


def run_screen(name: str, argv: list[str], monkeypatch) -> ModuleType:
    """Load research/NAME.py, run its `main` with `argv`, and return the module."""
    monkeypatch.syspath_prepend(str(RESEARCH))
    spec = importlib.util.spec_from_file_location(name, RESEARCH / f"{name}.py")
    screen = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(screen)
    monkeypatch.setattr(sys, "argv", [name, *argv])
    screen.main()
    return screen
