"""The synced planning world: env_p kept in line with what the prey senses, one step at a time.

The paper's env_p (Algorithm 1, lines 11-16; `detection.rollouts.planning_similarity`) is forked
from the true start state and replayed open loop, so a few wrong reconstructed actions take it
away from the real episode for good. Here the planning world is put back where the prey sees
things before every step, and asks only one step ahead:

1. From o_t alone: the prey at its observed position, the obstacles where o_t says, every
   predator seen in o_t at its observed position, and the unseen ones parked outside the arena
   (nothing of them is known, so they take no part).
2. For each move a of the five, one planning world in which every seen predator makes move a
   and the prey makes its real action a_t; one physics step gives f_k(a), where predator k would
   be after move a, walls, obstacles, the prey and the other predators' contacts included.
   Where two seen predators may touch (each other, or both the prey), one's move changes where
   the other ends: their moves are planned again with the others making the move that best
   explains where o_{t+1} shows them (JOINT_PASSES times).
3. A predator seen in o_t and o_{t+1} made a move the prey saw; its observed position y_k is
   scored against the predictions: p(y_k | a) = (1 - eps) N2(y_k; f_k(a), s^2 I) + eps U, with
   the noise s and the outlier mass eps fitted offline (`fit_move_noise`, from the true actions)
   and U one outlier density for every move.

Any model of the predators' moves then gives the likelihood of what the prey saw:
log p(y_k | model) = log sum_a P_model(a) p(y_k | a). A move blocked by a wall or a body gives
the same f_k for several a, and the likelihood sums them: nothing is read off a displacement.

The planning worlds persist over an episode (one Pymunk space per world and move, placed anew
every step; `sim.physics.PhysicsWorld.step_from`), so they are a deterministic function of the
prey's observations and actions only.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from sim.actions import DIRECTIONS, N_ACTIONS, STANDBY
from sim.config import WorldConfig
from sim.physics import N_AGENTS, N_PREDATORS, PhysicsWorld
from sim.scenario import PREY_POSITION, obstacle_positions, predator_positions, target_velocities

PARKED = 30.0
"""Unseen predators wait at (PARKED + 3k, PARKED) (m), far outside the walls."""

JOINT_PASSES = 2
"""How often the moves of predators that may touch are planned again, each time with the others'
moves read off the last pass."""

PROBABILITY_FLOOR = 0.01
"""A model's move probabilities are mixed with this much of the uniform, (1 - d) P + d / 5, so
that one move a model ruled out cannot rule the model out."""


def seen_in(obs: np.ndarray, config: WorldConfig) -> np.ndarray:
    """(..., 3) which predators (..., 14) observations show: a masked one reads mask_value."""
    obs = np.asarray(obs)
    return predator_positions(obs)[..., 0] != np.float32(config.mask_value)


class SyncedPlanner:
    """N worlds' synced planning worlds, five per world (one per move of a seen predator).

    Args:
        config: the world's constants.
        obs: (N, 14) the episodes' first observations (the obstacles are read from them).
    """

    def __init__(self, config: WorldConfig, obs: np.ndarray) -> None:
        self.config = config
        obs = np.asarray(obs, dtype=np.float64)
        parked = np.array([[0.0, 0.0]] + [[PARKED + 3.0 * k, PARKED] for k in range(3)])
        zero = np.zeros((N_AGENTS, 2))
        self._worlds = [[PhysicsWorld(config, parked, zero, obstacle_positions(o),
                                      np.zeros(N_PREDATORS, dtype=bool))
                         for _ in range(N_ACTIONS)] for o in obs]
        self._parked = parked[1:]
        self._velocities = (DIRECTIONS * config.predator_speed).tolist()  # per move (m/s)
        step = config.dt * config.predator_speed
        # Two bodies closer than this may touch during the step: two moves and a margin apart.
        self._reach = 2 * config.agent_radius + 2 * max(step, config.dt * config.prey_speed)

    def predict(self, obs: np.ndarray, prey_actions: np.ndarray,
                next_obs: np.ndarray) -> np.ndarray:
        """(N, 3, 5, 2) where each predator seen in `obs` (N, 14) would be after each of its
        moves, the prey making `prey_actions` (N,); NaN for the predators not seen, and for
        every predator of a world in which none is seen in both `obs` and `next_obs`.

        The other seen predators make the same move in a first pass. Where two seen predators
        may touch each other, or both the prey, during the step, the move of one changes where
        the other ends: then each such predator's moves are planned again with the others making
        the move that best explains where `next_obs` shows them (the same move if it does not).
        """
        obs, next_obs = np.asarray(obs), np.asarray(next_obs)
        seen = seen_in(obs, self.config)
        seen_next = seen_in(next_obs, self.config)
        predators = np.where(seen[:, :, None], predator_positions(obs).astype(np.float64),
                             self._parked)
        after = predator_positions(next_obs).astype(np.float64)
        prey_targets = target_velocities(np.asarray(prey_actions, dtype=np.int64),
                                         np.zeros((len(obs), 3), dtype=np.int64), self.config)
        out = np.full((len(obs), N_PREDATORS, N_ACTIONS, 2), np.nan)
        for n, worlds in enumerate(self._worlds):
            if not (seen[n] & seen_next[n]).any():
                continue  # no move of a predator the prey sees twice to score
            place = [*obs[n, PREY_POSITION].tolist(), *predators[n].reshape(-1).tolist()]
            prey = prey_targets[n, 0].tolist()
            for a, world in enumerate(worlds):
                out[n, :, a] = self._step(world, place, prey, np.full(3, a), seen[n])
            joint = self._interacting(np.array(place).reshape(4, 2), seen[n])
            if not joint.any():
                continue
            for _ in range(JOINT_PASSES):
                error = np.where(seen_next[n, :, None],
                                 ((out[n] - after[n, :, None]) ** 2).sum(axis=-1), np.inf)
                explained = np.where(seen_next[n], error.argmin(axis=1), -1)
                for k in np.flatnonzero(joint).tolist():
                    for a, world in enumerate(worlds):
                        moves = np.where(explained >= 0, explained, a)
                        moves[k] = a
                        out[n, k, a] = self._step(world, place, prey, moves, seen[n])[k]
        out[~seen] = np.nan
        return out

    def _step(self, world: PhysicsWorld, place: list[float], prey: list[float],
              moves: np.ndarray, seen: np.ndarray) -> np.ndarray:
        """(3, 2) the predators' positions after one step of `world` placed at `place`, the
        seen predators making `moves` (the parked ones stand still)."""
        velocities = self._velocities
        targets = [prey] + [velocities[m] if s else velocities[STANDBY]
                            for m, s in zip(moves.tolist(), seen.tolist(), strict=True)]
        return np.array(world.step_from(place, targets)[2:8]).reshape(3, 2)

    def _interacting(self, positions: np.ndarray, seen: np.ndarray) -> np.ndarray:
        """(3,) the seen predators whose move may change another seen predator's: within reach
        of one another, or both within reach of the prey."""
        d = np.linalg.norm(positions[:, None] - positions[None], axis=-1) < self._reach
        near = d[1:, 1:] & seen[:, None] & seen[None] & ~np.eye(3, dtype=bool)
        at_prey = d[0, 1:] & seen
        return near.any(axis=1) | (at_prey & (at_prey.sum() > 1))


def candidate_moves(obs: np.ndarray, actions: np.ndarray, config: WorldConfig) -> np.ndarray:
    """(T, N, 3, 5, 2) the synced planning world's f_k(a) at every step of N episodes.

    Args:
        obs: (T + 1, N, 14) the prey's observations o_0..o_T.
        actions: (T, N) the prey's actions.
    """
    planner = SyncedPlanner(config, obs[0])
    return np.stack([planner.predict(obs[t], actions[t], obs[t + 1])
                     for t in range(len(actions))])


def seen_moves(obs: np.ndarray, config: WorldConfig) -> np.ndarray:
    """(T, N, 3) bool: predator k was seen in o_t and o_{t+1}, of (T + 1, N, 14) observations."""
    seen = seen_in(obs, config)
    return seen[:-1] & seen[1:]


@dataclass(frozen=True)
class MoveNoise:
    """How far a seen move lands from the synced planning world's prediction of it."""

    std: float
    """s: the std of each coordinate of y_k - f_k(a) for the true move a (m)."""
    outlier: float
    """eps: the fraction of moves the planning world cannot predict (farther than
    OUTLIER_STDS * s from f_k of the true move: a contact with a predator the prey cannot see,
    pushes the solver resolves differently)."""
    outlier_radius: float
    """U = 1 / (pi R^2) with R this radius (m): one move's length (predator_speed * dt)."""

    def to_dict(self) -> dict[str, float]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> MoveNoise:
        return cls(float(data["std"]), float(data["outlier"]), float(data["outlier_radius"]))


OUTLIER_STDS = 5.0
STD_FLOOR = 1e-4
"""Smallest s (m): observations are float32, so positions are known to about 1e-7 m."""


def fit_move_noise(candidates: np.ndarray, obs: np.ndarray, true_actions: np.ndarray,
                   config: WorldConfig) -> MoveNoise:
    """Fit `MoveNoise` to offline episodes whose true predator actions are known.

    s is the RMS coordinate error of the true move's prediction over the moves within
    OUTLIER_STDS * s of it (iterated from the median), eps the fraction beyond.

    Args:
        candidates: (T, N, 3, 5, 2) `candidate_moves`.
        obs: (T + 1, N, 14) the observations.
        true_actions: (T, N, 3) the predators' real actions.
    """
    moves = seen_moves(obs, config)
    y = predator_positions(obs[1:]).astype(np.float64)
    predicted = np.take_along_axis(candidates, true_actions[..., None, None], axis=3)[..., 0, :]
    error = np.linalg.norm((y - predicted)[moves], axis=1)
    if not len(error):
        raise ValueError("no seen predator moves to fit the planning noise on")
    std = max(float(np.median(error)) / math.sqrt(2.0), STD_FLOOR)
    for _ in range(20):
        inside = error <= OUTLIER_STDS * std
        std = max(float(np.sqrt((error[inside] ** 2).mean() / 2.0)), STD_FLOOR)
    outlier = (1.0 + float((error > OUTLIER_STDS * std).sum())) / (len(error) + 2.0)
    return MoveNoise(std, outlier, config.predator_speed * config.dt)


def move_log_likelihoods(candidates: np.ndarray, obs: np.ndarray, probs: np.ndarray,
                         noise: MoveNoise, config: WorldConfig, *,
                         floor: float = PROBABILITY_FLOOR) -> np.ndarray:
    """(..., T, N) log-likelihood of the predator moves the prey saw at each step, summed over
    the predators seen in o_t and o_{t+1} (0 at a step with none), under move models `probs`.

    log p(y_k | P) = log sum_a P(a) [(1 - eps) N2(y_k; f_k(a), s^2 I) + eps U], with P mixed
    with `floor` of the uniform (PROBABILITY_FLOOR for learned models; 0 for exact ones).

    Args:
        candidates: (T, N, 3, 5, 2) `candidate_moves`.
        obs: (T + 1, N, 14) the observations.
        probs: (..., T, N, 3, 5) each model's probabilities of every predator's move.
        noise: the fitted `MoveNoise`.
        config: the world's constants.
    """
    moves = seen_moves(obs, config)
    y = predator_positions(obs[1:])[..., None, :].astype(np.float64)
    d2 = np.where(moves[..., None], ((y - candidates) ** 2).sum(axis=-1), 0.0)  # (T, N, 3, 5)
    s2 = noise.std ** 2
    log_gauss = math.log1p(-noise.outlier) - d2 / (2.0 * s2) - math.log(2.0 * math.pi * s2)
    log_outlier = math.log(noise.outlier) - math.log(math.pi * noise.outlier_radius ** 2)
    log_move = np.logaddexp(log_gauss, log_outlier)  # (T, N, 3, 5)
    p = (1.0 - floor) * np.asarray(probs, dtype=np.float64) + floor / N_ACTIONS
    top = log_move.max(axis=-1, keepdims=True)
    per_predator = np.log((p * np.exp(log_move - top)).sum(axis=-1)) + top[..., 0]
    return np.where(moves, per_predator, 0.0).sum(axis=-1)



def scored_moves(candidates: np.ndarray, obs: np.ndarray, noise: MoveNoise, config: WorldConfig,
                 *, learned: np.ndarray | None = None,
                 exact: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """The seen moves' (..., T, N) log-likelihoods (`move_log_likelihoods`) under the opponent
    models' move probabilities `learned` ("moves", floored by PROBABILITY_FLOOR) and under the
    scripted policies' `exact` ones ("ideal", unfloored), whichever is given; with each, also
    (1, T, N) under "none of these" (`none_of_these`: "moves_none", "ideal_none"), the
    alternative that the novelty test (`detection.novelty`) weighs the types against."""
    out = {}
    if learned is not None:
        out["moves"] = move_log_likelihoods(candidates, obs, learned, noise, config)
        out["moves_none"] = move_log_likelihoods(candidates, obs, none_of_these(learned),
                                                 noise, config)
    if exact is not None:
        out["ideal"] = move_log_likelihoods(candidates, obs, exact, noise, config, floor=0.0)
        out["ideal_none"] = move_log_likelihoods(candidates, obs, none_of_these(exact), noise,
                                                 config, floor=0.0)
    return out


def none_of_these(probs: np.ndarray) -> np.ndarray:
    """(1, ...) the move model of "none of these" from the types' (n_tau, ..., 5):
        P_none(a | o) = 1/2 * 1/5 + 1/2 * mean_tau P_tau(a | o),
    a team whose every move is, by halves, any move at all or any library type's move
    afresh: it explains a team that mixes the library's moves (one type's here, another's
    there) and one that makes moves no type makes (standing by, say) better than any one type,
    and each type's own moves worse than that type."""
    return 0.5 / N_ACTIONS + 0.5 * np.asarray(probs, dtype=np.float64).mean(axis=0,
                                                                          keepdims=True)
