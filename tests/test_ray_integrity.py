"""Ray and plugin files: a local Ray instance listens on 127.0.0.1 only, a task loads the
driver's plugin files from the sources it carries whatever its worker's folder holds, and two
plugin files of one name are two modules.

The tests that start a local Ray instance are skipped without the `ray` extra.
"""

from __future__ import annotations

import ipaddress
import os
import pickle
import sys
import traceback
from pathlib import Path
from types import ModuleType

import pytest

from learning.infra import cluster
from sim import plugins
from sim.plugins import load_plugins, plugin_files, plugin_sources

ROOT = Path(__file__).resolve().parents[1]
"""Where the workers import this module from (they start in the driver's folder)."""

pytestmark = pytest.mark.usefixtures("forget_plugins")

PLUGIN = '''"""A plugin file of the tests: its folder's word, a class, and an error of its own."""

VALUE = {value!r}


class Mine:
    """Found by name (pickle) in the module of this file only."""


def fail() -> None:
    raise RuntimeError("raised in the plugin of " + VALUE)
'''

DETECTOR = '''from tests.plugins.first_type import FirstType
from detection.detectors import register


@register
class Again(FirstType):
    name = "first-type-again"
'''


@pytest.fixture(autouse=True)
def no_shipped_sources(monkeypatch):
    """Every test starts with no plugin source read or received in this process."""
    monkeypatch.setattr(plugins, "_SOURCES", {})
    monkeypatch.setattr(plugins, "_RECEIVED", {})


def _write(folder: Path, value: str, text: str = PLUGIN) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "myplug.py"
    path.write_text(text.format(value=value))
    return path


def _modules_of(path: str) -> list[ModuleType]:
    return [m for m in list(sys.modules.values()) if getattr(m, "__file__", None) == path]


def _as_a_new_process(monkeypatch) -> None:
    """This process as a new Ray worker finds it: no plugin loaded yet."""
    plugins._load.cache_clear()
    monkeypatch.setattr(plugins, "_FILES", {})
    for name in [m for m in sys.modules if m.startswith("bayeslab_plugin_")]:
        monkeypatch.delitem(sys.modules, name)


def _probe(shared: object, plugin: str) -> tuple[str, str, str, str]:
    """A task: load `plugin` as a task's function does; (the module's VALUE, the file and the
    line its error's traceback names, the worker's folder)."""
    load_plugins([plugin])
    [path] = [p for p, name in plugin_files().items() if name == plugin]
    [module] = _modules_of(path)
    try:
        module.fail()
    except RuntimeError as error:
        frame = traceback.extract_tb(error.__traceback__)[-1]
    return module.VALUE, frame.filename, frame.line, os.getcwd()


def test_a_task_loads_the_drivers_plugin_file_from_its_source_in_any_folder(tmp_path,
                                                                            monkeypatch):
    driver, worker = tmp_path / "driver", tmp_path / "worker"
    mine = _write(driver, "driver")
    _write(worker, "worker")  # what the relative path names in the worker's folder
    monkeypatch.chdir(driver)
    load_plugins(["myplug.py"])
    shipped = plugin_sources()
    assert shipped == {"myplug.py": (str(mine), mine.read_bytes())}
    mine.unlink()  # the driver's file is not on the worker's machine
    _as_a_new_process(monkeypatch)
    monkeypatch.chdir(worker)
    value, where, line, _ = cluster._task(_probe, shipped, None, "myplug.py")
    assert (value, where) == ("driver", str(mine))
    assert line == 'raise RuntimeError("raised in the plugin of " + VALUE)'
    assert plugin_files() == {str(mine): "myplug.py"}  # its errors are the plugin's


def test_ray_workers_load_the_drivers_plugin_file_whatever_their_folder(tmp_path, monkeypatch):
    pytest.importorskip("ray")
    driver, elsewhere = tmp_path / "driver", tmp_path / "elsewhere"
    mine = _write(driver, "driver")
    _write(elsewhere, "elsewhere")
    monkeypatch.chdir(driver)
    load_plugins(["myplug.py"])
    monkeypatch.chdir(elsewhere)  # the folder the local instance's workers start in
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    [(_, (value, where, _, folder))] = cluster.ray_tasks(_probe, None, [("myplug.py",)],
                                                        address="", cpus=1)
    assert folder != str(driver)
    assert (value, where) == ("driver", str(mine))


def test_two_plugin_files_of_one_name_are_two_modules(tmp_path):
    a, b = _write(tmp_path / "a", "a"), _write(tmp_path / "b", "b")
    load_plugins([str(a), str(b)])
    [module_a], [module_b] = _modules_of(str(a)), _modules_of(str(b))
    assert (module_a.VALUE, module_b.VALUE) == ("a", "b")
    for module in (module_a, module_b):
        assert sys.modules[module.__name__] is module
        assert pickle.loads(pickle.dumps(module.Mine)) is module.Mine
    assert plugin_files().keys() >= {str(a), str(b)}


def test_a_plugin_file_named_by_two_paths_is_imported_once(tmp_path, monkeypatch):
    from detection.detectors import DETECTORS

    mine = _write(tmp_path, "", DETECTOR)
    monkeypatch.chdir(tmp_path)
    load_plugins(["myplug.py", str(mine), "./myplug.py"])
    [module] = _modules_of(str(mine))
    assert DETECTORS["first-type-again"] is module.Again


class _NotStarted(Exception):
    """Raised by a stand-in for ray.init: no instance is started."""


def test_a_local_ray_instance_is_started_on_127_0_0_1_and_a_cluster_joined_as_it_is(
        monkeypatch):
    ray = pytest.importorskip("ray")
    from ray._private import ray_constants

    initially, calls = ray_constants.ENABLE_RAY_CLUSTER, []

    def init(**kwargs):
        calls.append((kwargs, ray_constants.ENABLE_RAY_CLUSTER))
        raise _NotStarted

    monkeypatch.setattr(ray, "init", init)
    for address in ("", None, "10.1.2.3:6379"):
        with pytest.raises(_NotStarted):
            next(cluster.ray_tasks(_probe, None, [], address=address, cpus=2))
    (local, cluster_mode), (none, cluster_mode_too), (remote, as_it_is) = calls
    assert local == none and local["address"] == "local" and local["num_cpus"] == 2
    assert local["_node_ip_address"] == "127.0.0.1" and not local["include_dashboard"]
    assert not cluster_mode and not cluster_mode_too  # Ray keeps 127.0.0.1 as it is given
    assert remote["address"] == "10.1.2.3:6379" and "_node_ip_address" not in remote
    now = ray_constants.ENABLE_RAY_CLUSTER
    assert as_it_is == initially and now == initially


def _node_address(shared: object) -> str:
    import ray

    return ray.util.get_node_ip_address()


def _listening(process) -> set[str]:
    return {c.laddr.ip for c in process.net_connections("inet") if c.status == "LISTEN"}


def _loopback(ip: str) -> bool:
    address = ipaddress.ip_address(ip)
    return (getattr(address, "ipv4_mapped", None) or address).is_loopback


def test_a_local_ray_instance_listens_on_127_0_0_1_only():
    pytest.importorskip("ray")
    psutil = pytest.importorskip("psutil")
    tasks = cluster.ray_tasks(_node_address, None, [()], address="", cpus=1)
    _, node = next(tasks)  # the instance runs until the last result is taken
    ray_processes = psutil.Process().children(recursive=True)
    names = {p.name() for p in ray_processes}
    listening = set().union(*(_listening(p) for p in ray_processes))
    assert not list(tasks)
    assert node == "127.0.0.1"
    assert {"gcs_server", "raylet"} <= names and listening
    assert all(_loopback(ip) for ip in listening), listening
