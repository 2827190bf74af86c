"""Plugins: modules of your own, imported by name or by file, that register what they define.

A detector plugin defines a `detection.detectors.Detector` subclass and registers it with
`@register`; `bayeslab evaluate --plugin mydetector.py --detectors mine bayes-lab-a` then plays
it beside the paper's detectors, in every worker process, on the same shared episodes. An
opponent plugin defines a `sim.opponents.Opponent` subclass and registers it with
`@register_opponent`; `--opponent-plugin ambush.py` makes it known to every command and worker.
Both are loaded the same way (this module sits in `sim`, below every layer that loads them).

A plugin file (a path ending in .py) is imported as a module named after its resolved path
(`module_name`), so that two files of the same name in different folders are two modules, each
of whose classes can be found by name. Its source is kept (`plugin_sources`): a Ray task carries
the sources of the driver's plugin files (`learning.infra.cluster.ray_tasks`), and the worker
that runs it, on whatever machine and in whatever folder, loads each of them from that source
(`receive_sources`) under the driver's path, which its tracebacks name.
"""

from __future__ import annotations

import functools
import hashlib
import importlib
import importlib.abc
import importlib.util
import os
import re
import sys
from collections.abc import Iterable, Mapping
from pathlib import Path
from types import ModuleType

Source = tuple[str, bytes]
"""A plugin file's resolved path and its content."""

_FILES: dict[str, str] = {}
"""The source file of every plugin loaded in this process, and the plugin's name."""
_SOURCES: dict[str, Source] = {}
"""The path and content of every plugin file read in this process, by plugin name."""
_RECEIVED: dict[str, Source] = {}
"""Plugin files shipped from another process (`receive_sources`), loaded instead of a file."""


def plugin_files() -> dict[str, str]:
    """{source file: plugin name} of the plugins loaded in this process (to tell an error
    raised by a plugin's code from bad input)."""
    return dict(_FILES)


def plugin_sources() -> dict[str, Source]:
    """{plugin name: (resolved path, content)} of every plugin file loaded in this process, for
    another process to load the same code (`receive_sources`)."""
    return {plugin: source for plugin, source in _SOURCES.items() if source[0] in _FILES}


def receive_sources(sources: Mapping[str, Source]) -> None:
    """Make `load_plugins` load each of these plugin files (`plugin_sources` of another
    process) from the content given, under the path given, instead of reading the file that
    its name (a relative path, say) would name in this process."""
    _RECEIVED.update(sources)


def module_name(path: str) -> str:
    """The module name of the plugin file at the resolved `path`: bayeslab_plugin_<its stem>_<12
    hex digits of the path's SHA-256>, one of its own for every path."""
    stem = re.sub(r"\W", "_", Path(path).stem)
    return f"bayeslab_plugin_{stem}_{hashlib.sha256(os.fsencode(path)).hexdigest()[:12]}"


def load_plugins(plugins: Iterable[str]) -> None:
    """Import each plugin once per process: a dotted module name (looked up from the current
    folder too, as `python -m` does), or a path ending in .py (its shipped source instead,
    where `receive_sources` has one). A file named twice, by two paths that resolve alike, is
    one module, imported once.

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
            _load_file(plugin, _RECEIVED.get(plugin) or _read(plugin))
        else:
            _import(plugin)
    except (ImportError, OSError) as error:
        raise ValueError(f"cannot load plugin {plugin!r}: {error}") from None


def _read(plugin: str) -> Source:
    path = Path(plugin).resolve()
    return str(path), path.read_bytes()


def _load_file(plugin: str, source: Source) -> None:
    path, content = source
    name = module_name(path)
    _FILES.setdefault(path, plugin)  # before its code runs
    _SOURCES[plugin] = source
    if name in sys.modules:
        return  # the same file, named by another path
    loader = _SourceLoader(path, content)
    module = importlib.util.module_from_spec(
        importlib.util.spec_from_file_location(name, path, loader=loader))
    sys.modules[name] = module  # so that the module's classes can be found by name
    try:
        loader.exec_module(module)
    except BaseException:
        del sys.modules[name]
        raise


def _import(plugin: str) -> None:
    if "" not in sys.path and str(Path.cwd()) not in sys.path:
        sys.path.insert(0, str(Path.cwd()))  # as `python -m` would (uvicorn does too)
    spec = importlib.util.find_spec(plugin)
    if spec is not None and spec.origin:
        _FILES[str(Path(spec.origin).resolve())] = plugin  # before its code runs
    importlib.import_module(plugin)


class _SourceLoader(importlib.abc.Loader):
    """Runs a plugin file's content, compiled as Python compiles a source file (no bytecode
    cache written), as the module of the path it was read from; gives that content to
    tracebacks (`linecache`) where no file holds it."""

    def __init__(self, path: str, content: bytes) -> None:
        self.path, self.content = path, content

    def exec_module(self, module: ModuleType) -> None:
        code = compile(self.content, self.path, "exec", dont_inherit=True)
        exec(code, module.__dict__)

    def get_source(self, fullname: str) -> str:
        return importlib.util.decode_source(self.content)
