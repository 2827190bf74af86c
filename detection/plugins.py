"""Detectors of your own: the modules that register them, imported by name or by file.

A plugin is a module that defines a `detection.detectors.Detector` subclass and registers it
with `@register`; `bayeslab evaluate --plugin mydetector.py --detectors mine bayes-lab-a` then
plays it beside the paper's detectors, in every worker process, on the same shared episodes.
"""

from __future__ import annotations

import functools
import importlib
import importlib.util
import sys
from collections.abc import Iterable
from pathlib import Path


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
            try:
                spec.loader.exec_module(module)
            except BaseException:
                del sys.modules[name]
                raise
        else:
            if "" not in sys.path and str(Path.cwd()) not in sys.path:
                sys.path.insert(0, str(Path.cwd()))  # as `python -m` would (uvicorn does too)
            importlib.import_module(plugin)
    except (ImportError, OSError) as error:
        raise ValueError(f"cannot load detector plugin {plugin!r}: {error}") from None
