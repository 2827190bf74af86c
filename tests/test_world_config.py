"""The world's constants and layouts: what is refused in one line, and what is drawn."""

from dataclasses import replace

import numpy as np
import pytest

import sim
import sim.physics
from sim.scenario import (
    sample_layout,
)


@pytest.mark.parametrize(("changes", "match"), [
    ({"half_size": 0.0}, "WorldConfig.half_size must be positive, got 0.0"),
    ({"agent_radius": -0.3}, "WorldConfig.agent_radius must be positive"),
    ({"obstacle_radius": 0}, "WorldConfig.obstacle_radius must be positive"),
    ({"agent_mass": 0.0}, "WorldConfig.agent_mass must be positive"),
    ({"prey_speed": -1.2}, "WorldConfig.prey_speed must be positive"),
    ({"predator_speed": 0.0}, "WorldConfig.predator_speed must be positive"),
    ({"dt": -0.1}, "WorldConfig.dt must be positive"),
    ({"dt": float("nan")}, "WorldConfig.dt must be a finite number, got nan"),
    ({"vision_radius": float("inf")}, "WorldConfig.vision_radius must be a finite number"),
    ({"episode_steps": 0}, "WorldConfig.episode_steps must be a positive integer, got 0"),
    ({"episode_steps": 100.0}, "WorldConfig.episode_steps must be a positive integer"),
    ({"substeps": True}, "WorldConfig.substeps must be a positive integer"),
    ({"solver_iterations": -5}, "WorldConfig.solver_iterations must be a positive integer"),
    ({"spawn_gap": -0.1}, "WorldConfig.spawn_gap must not be negative"),
    ({"collision_slop": -0.002}, "WorldConfig.collision_slop must not be negative"),
    ({"greedy_noise": -0.05}, r"WorldConfig.greedy_noise is a probability in \[0, 1\]"),
    ({"circling_noise": 1.5}, r"WorldConfig.circling_noise is a probability in \[0, 1\]"),
    ({"circling_angle_deg": 120.0}, r"WorldConfig.circling_angle_deg must lie in \[0, 90\]"),
    ({"half_size": "4"}, "WorldConfig.half_size must be a finite number, got '4'"),
    ({"mask_value": -3.0}, r"WorldConfig.mask_value must lie outside the arena"),
    ({"max_speed": 1.0}, r"WorldConfig.max_speed must be at least the agents' speeds \(1.2\)"),
    ({"half_size": 0.5}, "WorldConfig.obstacle_radius plus spawn_gap must be below half_size"),
])
def test_a_non_physical_config_is_refused_with_one_line_naming_the_field(changes, match):
    with pytest.raises(ValueError, match=match) as caught:
        replace(sim.DEFAULT_CONFIG, **changes)
    assert "\n" not in str(caught.value)


def test_physical_configs_still_construct():
    assert replace(sim.DEFAULT_CONFIG) == sim.WorldConfig()
    # The boundaries are physical: noiseless predators, straight pursuit, touching spawns,
    # a cap at exactly the prey's speed, and the tests' smaller arena.
    replace(sim.DEFAULT_CONFIG, greedy_noise=0.0, circling_noise=1.0, circling_angle_deg=0.0,
            spawn_gap=0.0, max_speed=1.2, episode_steps=1)
    replace(sim.DEFAULT_CONFIG, half_size=3.0, mask_value=-4.0)


@pytest.mark.parametrize(("changes", "match"), [
    # Each obstacle fits alone (0.5 + 0.1 < 0.9), but two need centres 1.1 apart inside a
    # square of side 2 * (0.9 - 0.6) = 0.6, whose diagonal is 0.85.
    ({"half_size": 0.9}, "no room for obstacle 1 after 10000 draws"),
    # No point of the arena lies 10 m from the prey.
    ({"spawn_prey_clearance": 10.0}, "no room for predator 0 after 10000 draws"),
])
def test_an_impossible_layout_is_a_clear_error_not_an_endless_loop(changes, match):
    env = sim.PredatorPreyEnv(config=replace(sim.DEFAULT_CONFIG, **changes))
    with pytest.raises(ValueError, match=match) as caught:
        env.reset(seed=0)
    assert "\n" not in str(caught.value)


def test_the_default_layout_is_drawn_as_before_the_bound():
    """Seed 0's layout, as the unbounded rejection loop drew it: the first obstacle is the very
    first uniform draw in [-3.4, 3.4]^2 (half_size - obstacle_radius - spawn_gap = 3.4)."""
    agents, obstacles = sample_layout(np.random.default_rng(0), sim.DEFAULT_CONFIG)
    assert obstacles.tolist() == [[0.9313394737858895, -1.565450346405682],
                                  [-3.121380037233876, -3.287612078406002]]
    assert obstacles[0].tolist() == np.random.default_rng(0).uniform(-3.4, 3.4, 2).tolist()
    assert agents.tolist() == [[2.2555457222419615, 2.971840156399596],
                               [0.7677775855236955, 1.6523752390847881],
                               [0.31409993855104457, 3.132521451271931],
                               [2.2741455896750318, -3.5802827987749337]]
