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

Every prediction is the step of a world freshly built at the observed positions
(`sim.physics.PlanningWorld`): it is a function of o_t, a_t and the moves alone, whatever was
planned before, so that one world's predictions may be asked in any order, or not at all (a
world kept over an episode would carry its past into its next prediction through Chipmunk's
cached contacts). A seen predator clear of every other body, obstacle and
wall by more than any step can close (`clear_of_contact`) moves in a straight line, and its
f_k(a) is computed as Chipmunk integrates that line (`free_moves`), with the same bits; only a
world where a seen predator may touch something is stepped.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from sim.actions import DIRECTIONS, N_ACTIONS, STANDBY
from sim.config import WorldConfig
from sim.physics import N_AGENTS, N_PREDATORS, PlanningWorld, plan_steps
from sim.scenario import PREY_POSITION, obstacle_positions, predator_positions, target_velocities

PARKED = 30.0
"""Unseen predators wait at (PARKED + 3k, PARKED) (m), far outside the walls."""

PARKED_AT = np.array([[PARKED + 3.0 * k, PARKED] for k in range(N_PREDATORS)])
"""(3, 2) where each unseen predator waits (m)."""

JOINT_PASSES = 2
"""How often the moves of predators that may touch are planned again, each time with the others'
moves read off the last pass."""

CLEARANCE_MARGIN = 0.05
"""Extra distance (m) beyond the most that two bodies can close in one step (each moving at
most max_speed * dt, pushes included: measured at most 0.132 m against 0.16) before a seen
predator counts as clear of contact (`clear_of_contact`)."""

PROBABILITY_FLOOR = 0.01
"""A model's move probabilities are mixed with this much of the uniform, (1 - d) P + d / 5, so
that one move a model ruled out cannot rule the model out."""


def seen_in(obs: np.ndarray, config: WorldConfig) -> np.ndarray:
    """(..., 3) which predators (..., 14) observations show: a masked one reads mask_value."""
    obs = np.asarray(obs)
    return predator_positions(obs)[..., 0] != np.float32(config.mask_value)


class SyncedPlanner:
    """N worlds' synced planning worlds: one `PlanningWorld` per world (its obstacles), asked
once per move of the seen predators, each time afresh.

    Args:
        config: the world's constants.
        obs: (N, 14) the episodes' first observations (the obstacles are read from them).
    """

    def __init__(self, config: WorldConfig, obs: np.ndarray) -> None:
        self.config = config
        self._obstacles = obstacle_positions(np.asarray(obs, dtype=np.float64))  # (N, 2, 2)
        self.worlds = [PlanningWorld(config, o) for o in self._obstacles]
        self._move_velocities = DIRECTIONS * config.predator_speed  # (5, 2) per move (m/s)
        step = config.dt * config.predator_speed
        # Two bodies closer than this may touch during the step: two moves and a margin apart.
        self._reach = 2 * config.agent_radius + 2 * max(step, config.dt * config.prey_speed)

    def predict(self, obs: np.ndarray, prey_actions: np.ndarray, next_obs: np.ndarray, *,
                worlds: np.ndarray | None = None) -> np.ndarray:
        """(N, 3, 5, 2) where each predator seen in `obs` (N, 14) would be after each of its
        moves, the prey making `prey_actions` (N,); NaN for the predators not seen, and for
        every predator of a world in which none is seen in both `obs` and `next_obs`.
        `worlds` (N,) says which of the planner's worlds (their obstacles) each row is in:
        all, in order, by default.

        The other seen predators make the same move in a first pass. Where two seen predators
        may touch each other, or both the prey, during the step, the move of one changes where
        the other ends: then each such predator's moves are planned again with the others making
        the move that best explains where `next_obs` shows them (the same move if it does not).
        """
        obs, next_obs = np.asarray(obs), np.asarray(next_obs)
        seen = seen_in(obs, self.config)
        seen_next = seen_in(next_obs, self.config)
        predators = np.where(seen[:, :, None], predator_positions(obs).astype(np.float64),
                             PARKED_AT)
        after = predator_positions(next_obs).astype(np.float64)
        prey_targets = target_velocities(np.asarray(prey_actions, dtype=np.int64),
                                         np.zeros((len(obs), 3), dtype=np.int64), self.config)
        out = np.full((len(obs), N_PREDATORS, N_ACTIONS, 2), np.nan)
        scored = (seen & seen_next).any(axis=1)  # a move of a predator seen twice to score
        place = np.concatenate([obs[:, None, PREY_POSITION].astype(np.float64), predators], axis=1)
        worlds = np.arange(len(obs)) if worlds is None else np.asarray(worlds)
        clear = clear_of_contact(place, self._obstacles[worlds], self.config)
        free = scored & (clear | ~seen).all(axis=1)  # every seen predator touches nothing
        out[free] = free_moves(predators[free], self.config)
        planned = np.flatnonzero(scored & ~free)
        if len(planned):
            out[planned] = _Plans(self, planned, worlds, place, prey_targets[:, 0],
                                  seen[planned]).predict(seen_next[planned], after[planned])
        out[~seen] = np.nan
        return out

    def _interacting(self, place: np.ndarray, seen: np.ndarray) -> np.ndarray:
        """(M, 3) the seen predators whose move may change another seen predator's: within
        reach of one another, or both within reach of the prey (`place` (M, 4, 2), `seen`
        (M, 3))."""
        d = np.linalg.norm(place[:, :, None] - place[:, None], axis=-1) < self._reach
        near = (d[:, 1:, 1:] & seen[:, :, None] & seen[:, None]
                & ~np.eye(N_PREDATORS, dtype=bool))
        at_prey = d[:, 0, 1:] & seen
        return near.any(axis=2) | (at_prey & (at_prey.sum(axis=1) > 1)[:, None])


class _Plans:
    """The planning worlds' predictions for the rows of one `SyncedPlanner.predict` that need
    stepping, asked round by round (the first pass, then each joint pass), each round's
    predictions in one `plan_steps` call. A prediction is a function of its row's start and
    the moves alone (`PlanningWorld`), so each is asked once per row, and the bits are those of
    asking them one by one. A (row, moves) is known by its code, row * 125 plus the three
    moves as base-5 digits (an unseen predator's always STANDBY)."""

    def __init__(self, planner: SyncedPlanner, rows: np.ndarray, worlds: np.ndarray,
                 place: np.ndarray, prey: np.ndarray, seen: np.ndarray) -> None:
        self.planner = planner
        self.worlds = worlds[rows]
        self.place = place[rows]
        self.start = self.place.reshape(len(rows), -1)
        self.prey = prey[rows]
        self.seen = seen
        self.codes = np.zeros(0, dtype=np.int64)
        """The codes predicted so far, sorted."""
        self.known = np.zeros((0, N_PREDATORS, 2))
        """Where the predators end for each of `codes`."""

    def ask(self, m: np.ndarray, moves: np.ndarray) -> np.ndarray:
        """(Q, 3, 2) where the predators of rows `m` (Q,) end for `moves` (Q, 3) (the unseen
        ones' moves read as STANDBY), each (row, moves) predicted once."""
        moves = np.where(self.seen[m], moves, STANDBY)
        codes = m * N_ACTIONS ** N_PREDATORS + moves @ (N_ACTIONS ** np.arange(N_PREDATORS))[::-1]
        new = np.unique(codes)
        new = new[~np.isin(new, self.codes)]
        if len(new):
            row, digits = np.divmod(new, N_ACTIONS ** N_PREDATORS)
            new_moves = np.stack([digits // N_ACTIONS ** (N_PREDATORS - 1 - k) % N_ACTIONS
                                  for k in range(N_PREDATORS)], axis=1)
            targets = np.concatenate([self.prey[row][:, None],
                                      self.planner._move_velocities[new_moves]], axis=1)
            worlds = self.planner.worlds
            after = plan_steps([worlds[w] for w in self.worlds[row].tolist()], self.start[row],
                               targets)
            codes_all = np.concatenate([self.codes, new])
            order = np.argsort(codes_all, kind="stable")
            self.codes = codes_all[order]
            self.known = np.concatenate([self.known,
                                         after[:, 2:].reshape(-1, N_PREDATORS, 2)])[order]
        return self.known[np.searchsorted(self.codes, codes)]

    def predict(self, seen_next: np.ndarray, after: np.ndarray) -> np.ndarray:
        """(M, 3, 5, 2) `SyncedPlanner.predict` of the rows: every seen predator making each
        move a in a first pass, then the interacting ones' moves planned again (`JOINT_PASSES`)
        with the others making the move that best explains where `after` (M, 3, 2) shows them."""
        count = len(self.worlds)
        m = np.repeat(np.arange(count), N_ACTIONS)
        a = np.tile(np.arange(N_ACTIONS), count)
        out = self.ask(m, np.repeat(a[:, None], N_PREDATORS, axis=1))  # (M * 5, 3, 2)
        out = out.reshape(count, N_ACTIONS, N_PREDATORS, 2).transpose(0, 2, 1, 3).copy()
        rows, ks = np.nonzero(self.planner._interacting(self.place, self.seen))
        if not len(rows):
            return out
        rows, ks = np.repeat(rows, N_ACTIONS), np.repeat(ks, N_ACTIONS)
        a = np.tile(np.arange(N_ACTIONS), len(rows) // N_ACTIONS)
        for _ in range(JOINT_PASSES):
            error = np.where(seen_next[rows][:, :, None],
                             ((out[rows] - after[rows][:, :, None]) ** 2).sum(axis=-1), np.inf)
            explained = np.where(seen_next[rows], error.argmin(axis=2), -1)
            moves = np.where(explained >= 0, explained, a[:, None])
            moves[np.arange(len(rows)), ks] = a
            out[rows, ks, a] = self.ask(rows, moves)[np.arange(len(rows)), ks]
        return out


def clear_of_contact(place: np.ndarray, obstacles: np.ndarray,
                     config: WorldConfig) -> np.ndarray:
    """(N, 3) whether each predator is sure to touch nothing during the step: farther from
    every other agent than 2 r + 2 max_speed dt, from every obstacle than r + R + max_speed dt
    and from every wall than r + max_speed dt, each plus CLEARANCE_MARGIN.

    Args:
        place: (N, 4, 2) the prey and the predators where the planning world puts them (m).
        obstacles: (N, 2, 2) the obstacles' centres (m).
    """
    reach = config.max_speed * config.dt + CLEARANCE_MARGIN
    predators = place[:, 1:]
    apart = np.linalg.norm(predators[:, :, None] - place[:, None], axis=-1)  # (N, 3, 4)
    apart[:, np.arange(N_PREDATORS), np.arange(1, N_AGENTS)] = np.inf  # itself
    clear = (apart > 2 * config.agent_radius + reach + config.max_speed * config.dt).all(axis=2)
    to_obstacle = np.linalg.norm(predators[:, :, None] - obstacles[:, None], axis=-1)
    clear &= (to_obstacle > config.agent_radius + config.obstacle_radius + reach).all(axis=2)
    clear &= (np.abs(predators) < config.half_size - config.agent_radius - reach).all(axis=2)
    return clear


def free_moves(predators: np.ndarray, config: WorldConfig) -> np.ndarray:
    """(..., 3, 5, 2) where predators at (..., 3, 2) (m) would be after each of their moves,
    touching nothing: Chipmunk's integration of a free body, p <- p + (v + 0) h at every
    substep h (its velocity update leaves v as it is: no gravity, damping 1, no force), in the
    same floating-point operations, so the bits are those of a stepped `PlanningWorld`."""
    step = DIRECTIONS * config.predator_speed * (config.dt / config.substeps)  # (5, 2): v h
    p = np.broadcast_to(predators[..., None, :], (*predators.shape[:-1], N_ACTIONS, 2))
    for _ in range(config.substeps):
        p = p + step
    return p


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


@dataclass(frozen=True)
class MoveDensities:
    """p(y_k | a) of every seen predator move under each of its moves a, as
    `move_log_likelihoods` reads them: one move model or many (`mixture_log_likelihoods`)."""

    seen: np.ndarray
    """(T, N, 3) predator k was seen in o_t and o_{t+1} (`seen_moves`)."""
    scaled: np.ndarray
    """(T, N, 3, 5) p(y_k | a) divided by its largest over a (1 for a predator not seen)."""
    log_top: np.ndarray
    """(T, N, 3) log of that largest."""

    def of_worlds(self, rows: np.ndarray) -> MoveDensities:
        """The densities of the N worlds `rows` alone."""
        return MoveDensities(self.seen[:, rows], self.scaled[:, rows], self.log_top[:, rows])


def move_densities(candidates: np.ndarray, obs: np.ndarray, noise: MoveNoise,
                   config: WorldConfig) -> MoveDensities:
    """p(y_k | a) = (1 - eps) N2(y_k; f_k(a), s^2 I) + eps U of the seen moves.

    Args:
        candidates: (T, N, 3, 5, 2) `candidate_moves`.
        obs: (T + 1, N, 14) the observations.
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
    top = log_move.max(axis=-1, keepdims=True)
    return MoveDensities(moves, np.exp(log_move - top), top[..., 0])


def mixture_log_likelihoods(densities: MoveDensities, probs: np.ndarray,
                            floor: float = PROBABILITY_FLOOR) -> np.ndarray:
    """(..., T, N) log sum_a P(a) p(y_k | a) summed over the seen predators (0 at a step with
    none), with P the move models `probs` (..., T, N, 3, 5) mixed with `floor` of the uniform,
    (1 - floor) P + floor / 5."""
    p = (1.0 - floor) * np.asarray(probs, dtype=np.float64) + floor / N_ACTIONS
    per_predator = np.log((p * densities.scaled).sum(axis=-1)) + densities.log_top
    return np.where(densities.seen, per_predator, 0.0).sum(axis=-1)


def move_log_likelihoods(candidates: np.ndarray, obs: np.ndarray, probs: np.ndarray,
                         noise: MoveNoise, config: WorldConfig, *,
                         floor: float = PROBABILITY_FLOOR) -> np.ndarray:
    """(..., T, N) log-likelihood of the predator moves the prey saw at each step, summed over
    the predators seen in o_t and o_{t+1} (0 at a step with none), under move models `probs`.

    log p(y_k | P) = log sum_a P(a) [(1 - eps) N2(y_k; f_k(a), s^2 I) + eps U], with P mixed
    with `floor` of the uniform (PROBABILITY_FLOOR for learned models; 0 for exact ones)
    (`move_densities`, then `mixture_log_likelihoods`).

    Args:
        candidates: (T, N, 3, 5, 2) `candidate_moves`.
        obs: (T + 1, N, 14) the observations.
        probs: (..., T, N, 3, 5) each model's probabilities of every predator's move.
        noise: the fitted `MoveNoise`.
        config: the world's constants.
    """
    return mixture_log_likelihoods(move_densities(candidates, obs, noise, config), probs,
                                   floor)


def scored_under(densities: MoveDensities, probs: np.ndarray, signal: str, *,
                 floor: float = PROBABILITY_FLOOR) -> dict[str, np.ndarray]:
    """{signal: (..., T, N) the seen moves' log-likelihoods under the move models `probs`,
    signal + "_none": (1, T, N) under "none of these" (`none_of_these`)}
    (`mixture_log_likelihoods`)."""
    return {signal: mixture_log_likelihoods(densities, probs, floor),
            f"{signal}_none": mixture_log_likelihoods(densities, none_of_these(probs), floor)}


def none_of_these(probs: np.ndarray) -> np.ndarray:
    """(1, ...) the move model of "none of these" from the types' (n_tau, ..., 5):
        P_none(a | o) = 1/2 * 1/5 + 1/2 * mean_tau P_tau(a | o),
    a team whose every move is, by halves, any move at all or any library type's move
    afresh: it explains a team that mixes the library's moves (one type's here, another's
    there) and one that makes moves no type makes (standing by, say) better than any one type,
    and each type's own moves worse than that type."""
    return 0.5 / N_ACTIONS + 0.5 * np.asarray(probs, dtype=np.float64).mean(axis=0,
                                                                          keepdims=True)
