import gc
import weakref

import numpy as np
import pytest

import sim.physics
from sim.config import DEFAULT_CONFIG
from sim.garbage_collection import collect_when_told
from sim.physics import PhysicsWorld


def _world(*, in_pymunk: bool = False) -> PhysicsWorld:
    agents = np.array([[0.0, 0.0], [2.0, 2.0], [-2.0, 2.0], [2.0, -2.0]])
    return PhysicsWorld(DEFAULT_CONFIG, agents, np.zeros((4, 2)),
                        np.array([[-2.0, -2.0], [3.0, 0.0]]), np.zeros(3, dtype=bool),
                        in_pymunk=in_pymunk)


def test_a_dropped_world_built_in_pymunk_is_garbage_only_the_collector_frees():
    with collect_when_told():
        world = _world(in_pymunk=True)
        alive = weakref.ref(world)
        del world
        assert alive() is not None  # a reference cycle: dropping it does not free it
        gc.collect()
        assert alive() is None


@pytest.mark.skipif(sim.physics._chipmunk_loops is None,
                    reason="sim._chipmunk_loops was not built (no C compiler at install)")
def test_a_dropped_world_built_in_c_is_freed_at_once():
    with collect_when_told():
        world = _world()
        alive = weakref.ref(world)
        del world
        assert alive() is None  # no cycle: its Chipmunk objects went with it


def test_automatic_collection_is_off_inside_and_restored_after():
    assert gc.isenabled()
    with collect_when_told():
        assert not gc.isenabled()
    assert gc.isenabled() and gc.get_freeze_count() == 0
    with pytest.raises(RuntimeError), collect_when_told():
        raise RuntimeError("the block failed")
    assert gc.isenabled() and gc.get_freeze_count() == 0


def test_a_disabled_collector_stays_disabled():
    gc.disable()
    try:
        with collect_when_told():
            pass
        assert not gc.isenabled()
    finally:
        gc.enable()


def test_as_a_decorator_the_collector_is_off_during_every_call():
    @collect_when_told()
    def collector_enabled() -> bool:
        return gc.isenabled()

    assert collector_enabled() is False and collector_enabled() is False
    assert gc.isenabled()
