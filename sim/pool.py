"""Parametric scripted predator teams, for a pool of opponents beside the paper's four.

Load it as an opponent plugin by its module name, `--opponent-plugin sim.pool` (with
`examples/chaser.py` and `examples/ambush.py`, for every member of `POOL`). Every team is a
`ScriptedTeam`, so it states its move probabilities (the ideal observer and
`bayeslab diversity` read them), and each reads positions only. The families:

- `pool-orbit-*`: pursuit along the line to the prey turned by a fixed angle, each predator
  taking the move closest to that heading (the paper's `clockwise` and `counterclockwise` turn
  it by +35 and -35 degrees); random moves with probability `ORBIT_NOISE`.
- `pool-vertical-noisy`, `pool-horizontal-noisy`: the paper's greedy teams with random moves
  with probability `NOISY`.
- `pool-surround-*`: coordinated: predator k closes in on the point at a fixed radius from the
  prey in the direction 90 + 120 k degrees, so the three close in from three sides.
- `pool-roles-*`: independent predators with different rules: each predator of the team plays
  another rule (a paper team's, or the longer axis to the prey).
- `pool-trained-*`: teams trained on the PettingZoo API of this world by
  `examples/pettingzoo_team.py` (A2C, at the seeds and training lengths of `TRAINED`), their
  networks shipped in `sim/pool_teams/` and run here in NumPy: each predator's move is drawn
  from the network's probabilities by the world's noise, so the probabilities are stated
  exactly.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from sim.actions import N_ACTIONS
from sim.config import WorldConfig
from sim.opponents import (
    OPPONENT_NAMES,
    OPPONENTS,
    Circling,
    Horizontal,
    Opponent,
    PredatorView,
    ScriptedTeam,
    Vertical,
    longer_axis_move,
    moves_by_noise,
    register_opponent,
)
from sim.scenario import predator_observations

ORBIT_NOISE = 0.05
"""Random-move probability of the orbit family."""
NOISY = 0.25
"""Random-move probability of the noisy greedy teams."""
FORMATION_NOISE = 0.05
"""Random-move probability of the surround and roles families."""

Choose = Callable[[PredatorView, WorldConfig], np.ndarray]
"""What the predators see -> (..., 3) int64 the move each picks."""


def surround(radius: float) -> Choose:
    """Predator k closes in on the prey plus `radius` metres at 90 + 120 k degrees."""
    angles = np.radians(90.0 + 120.0 * np.arange(3))
    points = radius * np.stack([np.cos(angles), np.sin(angles)], axis=-1)  # (3, 2)
    return lambda view, config: longer_axis_move(view.offsets + points)


def paper(name: str) -> Choose:
    """The move each predator of the paper's team `name` picks."""
    return lambda view, config: OPPONENTS[name].choose(view, config)


def roles(rules: Sequence[Choose]) -> Choose:
    """Predator k plays `rules[k]`."""
    def choose(view: PredatorView, config: WorldConfig) -> np.ndarray:
        return np.stack([rules[k](view, config)[..., k] for k in range(3)], axis=-1)
    return choose


def longer_axis(view: PredatorView, config: WorldConfig) -> np.ndarray:
    """The move along the longer axis to the prey."""
    return longer_axis_move(view.offsets)


def _register(name: str, base: type[Opponent], eps: float, doc: str,
              **methods: Callable) -> type[Opponent]:
    """Register `base` as the team `name`, with random moves at `eps` and `methods` of its
    own."""

    def random_move_probability(self: Opponent, config: WorldConfig) -> float:
        return eps

    return register_opponent(type(f"Pool[{name}]", (base,), {
        "name": name, "random_move_probability": random_move_probability,
        "__module__": __name__, "__doc__": doc, **methods}))


def _orbit(name: str, degrees: float) -> type[Opponent]:
    """Register the `Circling` team `name` that turns the line to the prey by `degrees`."""

    def radians(self: Circling, config: WorldConfig) -> float:
        return math.radians(degrees)

    return _register(name, Circling, ORBIT_NOISE,
                     f"The line to the prey turned by {degrees:g} degrees.", radians=radians)


def _noisy(name: str, base: type[Opponent]) -> type[Opponent]:
    """Register the paper's greedy team `base` with random moves at `NOISY` as `name`."""
    return _register(name, base, NOISY, f"`{base.name}` with more random moves.")


def _team(name: str, rule: Choose, eps: float, doc: str) -> type[Opponent]:
    """Register the `ScriptedTeam` `name` that plays `rule` with random moves at `eps`."""

    def choose(self: ScriptedTeam, view: PredatorView, config: WorldConfig) -> np.ndarray:
        return rule(view, config)

    return _register(name, ScriptedTeam, eps, doc, choose=choose)


ORBITS: dict[str, float] = {"pool-orbit-20": 20.0, "pool-orbit-60": 60.0,
                            "pool-orbit-neg20": -20.0, "pool-orbit-neg60": -60.0}
"""The orbit family: each team's turn angle, in degrees."""

NOISY_TEAMS: dict[str, type[Opponent]] = {"pool-vertical-noisy": Vertical,
                                          "pool-horizontal-noisy": Horizontal}
"""The noisy greedy teams and the paper's team each plays."""

FORMATIONS: dict[str, tuple[Choose, float, str]] = {
    "pool-surround-1m": (surround(1.0), FORMATION_NOISE, "closing in from three sides, 1 m"),
    "pool-surround-2m": (surround(2.0), FORMATION_NOISE, "closing in from three sides, 2 m"),
    "pool-roles-vhc": (roles([paper("vertical"), paper("horizontal"), paper("clockwise")]),
                       FORMATION_NOISE, "vertical, horizontal and clockwise predators"),
    "pool-roles-ccl": (roles([paper("clockwise"), paper("counterclockwise"), longer_axis]),
                       FORMATION_NOISE, "clockwise, counterclockwise and longer-axis predators"),
}
"""The surround and roles families: each team's rule, random-move probability and what it
does."""

FAMILIES: tuple[str, ...] = (*ORBITS, *NOISY_TEAMS, *FORMATIONS)
"""Every scripted family member, by name."""


TEAMS = Path(__file__).resolve().parent / "pool_teams"
"""Where the trained teams' networks are (`<name>.npz`: w0, b0, w1, b1, w2, b2)."""

TRAINED: dict[str, str] = {
    "pool-trained-s1-e1000": "seed 1, 1000 training episodes",
    "pool-trained-s2-e2000": "seed 2, 2000 training episodes",
    "pool-trained-s3-e3000": "seed 3, 3000 training episodes",
    "pool-trained-s4-e4000": "seed 4, 4000 training episodes",
}
"""Every trained team: `python examples/pettingzoo_team.py --seed S --episodes E`."""


class TrainedTeam(Opponent):
    """A team of `examples/pettingzoo_team.py`'s network (14 -> 64 -> 64 -> 5, tanh), on the
    predators' observations without their own velocities, in float64 NumPy: P(a | view) is
    its softmax, and predator k moves by the inverse CDF at noise[..., k, 0]."""

    layers: tuple[tuple[np.ndarray, np.ndarray], ...]

    def move_probabilities(self, view: PredatorView, config: WorldConfig) -> np.ndarray:
        lead = view.positions.shape[:-2]
        positions = view.positions.reshape(-1, 4, 2)
        x = predator_observations(positions, np.zeros_like(positions),  # positions only
                                  view.obstacles.reshape(-1, 2, 2))
        h = x.reshape(-1, x.shape[-1]).astype(np.float64)
        for k, (w, b) in enumerate(self.layers):
            # einsum's own loops: each row's sums in one order, whatever the batch
            h = np.einsum("ni,ji->nj", h, w) + b
            if k < len(self.layers) - 1:
                h = np.tanh(h)
        e = np.exp(h - h.max(axis=-1, keepdims=True))
        return (e / e.sum(axis=-1, keepdims=True)).reshape(*lead, 3, N_ACTIONS)

    def act(self, view: PredatorView, noise: np.ndarray, config: WorldConfig) -> np.ndarray:
        return moves_by_noise(self.move_probabilities(view, config), noise)


def _trained(name: str, doc: str) -> type[Opponent]:
    with np.load(TEAMS / f"{name}.npz") as data:
        layers = tuple((data[f"w{k}"].astype(np.float64), data[f"b{k}"].astype(np.float64))
                       for k in range(3))
    cls = type(f"Pool[{name}]", (TrainedTeam,), {"name": name, "layers": layers,
                                                 "__module__": __name__, "__doc__": doc})
    return register_opponent(cls)


def register_families() -> None:
    """Register every member of the families and every trained team not registered yet (the
    module's import does)."""
    for name, degrees in ORBITS.items():
        if name not in OPPONENTS:
            _orbit(name, degrees)
    for name, base in NOISY_TEAMS.items():
        if name not in OPPONENTS:
            _noisy(name, base)
    for name, (rule, eps, doc) in FORMATIONS.items():
        if name not in OPPONENTS:
            _team(name, rule, eps, doc)
    for name, doc in TRAINED.items():
        if name not in OPPONENTS:
            _trained(name, doc)


register_families()

POOL: tuple[str, ...] = (*OPPONENT_NAMES, "chaser", "ambush", *FAMILIES, *TRAINED)
"""The pool's 20 members: the paper's four, the two example plugins, the scripted families and
the trained teams."""


SEVEN: tuple[str, ...] = (*OPPONENT_NAMES, "pool-vertical-noisy", "pool-surround-1m",
                          "pool-orbit-20")
"""A pool of seven for small runs on the shipped library: split at SEVEN_SPLIT, its seen half
is the paper's four."""
SEVEN_SPLIT = 41


def split(names: Sequence[str], seed: int) -> tuple[list[str], list[str]]:
    """(seen, unseen): `names` in the order of a permutation drawn from `seed`, cut in half
    (the seen half the larger by one for an odd count); each half in `names`' order."""
    order = np.random.default_rng(seed).permutation(len(names))
    seen = set(order[:(len(names) + 1) // 2].tolist())
    return ([n for i, n in enumerate(names) if i in seen],
            [n for i, n in enumerate(names) if i not in seen])
