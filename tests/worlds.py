"""Worlds built for the tests of sim/."""

import sim


def env_in_contact(opponent: str = "vertical") -> sim.PredatorPreyEnv:
    """An env mid-episode with a predator touching the prey (a standing prey gets caught)."""
    env = sim.PredatorPreyEnv(opponent=opponent)
    for seed in range(50):
        env.reset(seed=seed)
        for _ in range(90):
            env.step(4)
            if any(env.world.touching):
                return env
    raise AssertionError("no contact found")
