"""Plugins: modules of your own, imported by name or by file, that register what they define.

A detector plugin defines a `detection.detectors.Detector` subclass and registers it with
`@register`; `bayeslab evaluate --plugin mydetector.py --detectors mine bayes-lab-a` then plays
it beside the paper's detectors, in every worker process, on the same shared episodes. An
opponent plugin defines a `sim.opponents.Opponent` subclass and registers it with
`@register_opponent`; `--opponent-plugin ambush.py` makes it known to every command and worker.
Both are loaded the same way (this module sits in `sim`, below every layer that loads them).
"""

from __future__ import annotations

import functools
import importlib
import importlib.util
import sys
from collections.abc import Iterable
from pathlib import Path

_FILES: dict[str, str] = {}
"""The source file of every plugin loaded in this process, and the plugin's name."""


def plugin_files() -> dict[str, str]:
    """{source file: plugin name} of the plugins loaded in this process (to tell an error
    raised by a plugin's code from bad input)."""
    return dict(_FILES)


def load_plugins(plugins: Iterable[str]) -> None:
    """Import each plugin once per process: a dotted module name (looked up from the current
    folder too, as `python -m` does), or a path ending in .py.

    Raises:
        ValueError: one line, for a module that cannot be found or a file that cannot be read
            (errors raised by the plugin's own code propagate as they are).
    """
    for plugin in plugins:
        _load(plugin)


@functools.cache
def _load(plugin: str) -> None:
    try:
        if plugin.endswith(".py"):
            path = Path(plugin).resolve()
            name = f"bayeslab_plugin_{path.stem}"
            spec = importlib.util.spec_from_file_location(name, path)
            module = importlib.util.module_from_spec(spec)
            sys.modules[name] = module  # so that the module's classes can be found by name
            _FILES[str(path)] = plugin
            try:
                spec.loader.exec_module(module)
            except BaseException:
                del sys.modules[name]
                raise
        else:
            if "" not in sys.path and str(Path.cwd()) not in sys.path:
                sys.path.insert(0, str(Path.cwd()))  # as `python -m` would (uvicorn does too)
            spec = importlib.util.find_spec(plugin)
            if spec is not None and spec.origin:
                _FILES[str(Path(spec.origin).resolve())] = plugin  # before its code runs
            importlib.import_module(plugin)
    except (ImportError, OSError) as error:
        raise ValueError(f"cannot load plugin {plugin!r}: {error}") from None
