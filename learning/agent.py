"""A trained pair (pi_i, x_i) played online: acting in many worlds and reconstructing episodes."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch.nn import functional as F

from learning.networks import (
    FEATURE_DIM,
    POLICY_FEATURE_DIM,
    ActorCritic,
    OpponentModel,
    pad_rows,
)
from sim.actions import N_ACTIONS
from sim.physics import N_OBSTACLES, N_PREDATORS
from sim.scenario import OBS_DIM

try:  # the C loops of the features (`learning/_feature_loops.c`), where `pip install` built them
    from learning import _feature_loops
except ImportError:  # the same bits in numpy
    _feature_loops = None


@dataclass(frozen=True)
class Reconstruction:
    """What the opponent model x_i infers about the predators from one prey episode.

    Row t refers to step t: the predators' observation before the step and the action they take
    during it (the same alignment as the training targets).
    """

    action_probs: np.ndarray
    """(T, 3, 5) float32 decoded probabilities of each predator's action."""
    actions: np.ndarray
    """(T, 3) int64 the most probable action of each predator (a*_{-1,recon})."""
    observations: np.ndarray
    """(T, 3, 14) float32 decoded predator observations, in metres (layout of
    `sim.scenario.predator_observations`)."""


def _inputs(model: OpponentModel, policy: ActorCritic, obs: np.ndarray,
            prev: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
    """(N, 14) float32 observations and (N,) previous actions -> (the encoder's
    (1, N, FEATURE_DIM + 5) `embed_inputs`, the policy's (N, 52) `PolicyFeatures`), in C
    (`learning/_feature_loops.c`) or numpy (`ObservationFeatures.numpy`), with the modules'
    bits."""
    if _feature_loops is not None and policy.features.half_size == model.features.half_size:
        return _inputs_in_c(model.features.half_size, policy.features.reach, obs, prev)
    features = model.features.numpy(obs)
    policy_features = (policy.features.extend_numpy(features)
                       if policy.features.half_size == model.features.half_size
                       else policy.features.numpy(obs))
    return _embed_inputs(features[np.newaxis], prev[np.newaxis]), torch.from_numpy(policy_features)


def policy_features(policy: ActorCritic, obs: np.ndarray) -> torch.Tensor:
    """(N, 52) `PolicyFeatures` of (N, 14) float32 observations, with the module's bits: by
    the C loops where built (`_inputs`), else in numpy."""
    if _feature_loops is None:
        return torch.from_numpy(policy.features.numpy(obs))
    half = policy.features.half_size
    return _inputs_in_c(half, policy.features.reach, obs, np.full(len(obs), -1))[1]


def _inputs_in_c(half_size: float, reach: float, obs: np.ndarray,
                 prev: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
    """`_inputs` by the C loops: the bodies' distances between their two calls are torch's
    own, as in `PolicyFeatures.extend_numpy`."""
    n = len(obs)
    embed, bodies = _embedding_in_c(half_size, obs, prev)
    distance = np.ascontiguousarray(
        torch.linalg.vector_norm(torch.from_numpy(bodies), 2, [-1]).numpy())
    out = np.empty((n, POLICY_FEATURE_DIM), dtype=np.float32)
    _feature_loops.extend(n, embed.numpy().ctypes.data, FEATURE_DIM + N_ACTIONS,
                          distance.ctypes.data, reach, out.ctypes.data)
    return embed.unsqueeze(0), torch.from_numpy(out)


def _embedding_in_c(half_size: float, obs: np.ndarray,
                    prev: np.ndarray) -> tuple[torch.Tensor, np.ndarray]:
    """`_embed_inputs` of the `ObservationFeatures` of (M, 14) observations and (M,) previous
    actions by the C loops, (M, FEATURE_DIM + 5), and the (M, 5, 2) offsets of the bodies
    from the prey that `PolicyFeatures` reads."""
    m = len(obs)
    obs = np.ascontiguousarray(obs, dtype=np.float32)
    prev = np.ascontiguousarray(prev, dtype=np.int64)
    if obs.shape != (m, OBS_DIM) or prev.shape != (m,):  # C reads exactly these
        raise ValueError(f"expected ({m}, {OBS_DIM}) observations and ({m},) previous actions, "
                         f"got {obs.shape} and {prev.shape}")
    embed = torch.zeros((m, FEATURE_DIM + N_ACTIONS))  # a torch allocation: `_embed_inputs`
    bodies = np.empty((m, N_PREDATORS + N_OBSTACLES, 2), dtype=np.float32)
    _feature_loops.features(m, obs.ctypes.data, prev.ctypes.data, half_size,
                            embed.numpy().ctypes.data, bodies.ctypes.data)
    return embed, bodies


def _embed_inputs(features: np.ndarray, prev: np.ndarray) -> torch.Tensor:
    """`OpponentModel.embed_inputs` of (..., FEATURE_DIM) numpy features and (...) previous
    actions, bit for bit."""
    # a torch allocation, as the modules' own inputs are: a BLAS may round by alignment
    embed = torch.zeros((*prev.shape, FEATURE_DIM + N_ACTIONS))
    view = embed.numpy()
    view[..., :FEATURE_DIM] = features
    acted = np.nonzero(prev >= 0)
    view[(*acted, FEATURE_DIM + prev[acted])] = 1.0  # one-hot; none before the first
    return embed



class Agent:
    """The prey playing response policy pi_i with opponent model x_i in N worlds at once.

    At every step the encoder of x_i takes the observation and the agent's own previous action,
    updates its GRU state, and gives q(z | phi); the policy acts on (o, z). The networks'
    inputs are computed in C (`learning/_feature_loops.c`) or numpy
    (`ObservationFeatures.numpy`), with the modules' bits. A greedy
    agent may also act in some of its worlds only (`act_in`), its memory of the others brought
    up to date later (`remember`), as the step-level player needs.

    Two modes, fixed at construction:

    * greedy (default): z is the mean of q and the action the most probable one, so the agent is
      a deterministic function of its observations (no generator is used);
    * sampling (`greedy=False`): z ~ q(z | phi) and a ~ pi(. | o, z), as in training, with every
      draw from the agent's own generator, seeded at construction and optionally re-seeded by
      `reset(seed=...)`; the same seed and observations give the same actions.

    Args:
        policy: the trained actor-critic pi_i.
        model: the trained opponent model x_i.
        greedy: act greedily (see above) or sample.
        seed: seed of the sampling generator.
    """

    def __init__(
        self, policy: ActorCritic, model: OpponentModel, *, greedy: bool = True, seed: int = 0
    ) -> None:
        self.policy = policy.eval()
        self.model = model.eval()
        self.greedy = greedy
        self.generator = torch.Generator().manual_seed(seed)
        self._state: torch.Tensor | None = None
        self._prev: torch.Tensor | None = None
        self.latest_mean: np.ndarray | None = None
        """(N, latent) the mean of q(z | phi) in every world at the last `act` (the R worlds
        of the last `act_in`)."""

    @property
    def n_worlds(self) -> int:
        """Number of worlds of the current episodes (0 before the first `reset`)."""
        return 0 if self._prev is None else len(self._prev)

    def reset(self, n_worlds: int, *, seed: int | None = None) -> None:
        """Start new episodes in n_worlds worlds (clears the encoder's memory).

        Args:
            n_worlds: number of worlds that `act` will receive observations of.
            seed: if given, re-seed the sampling generator.
        """
        if n_worlds < 1:
            raise ValueError(f"n_worlds must be at least 1, got {n_worlds}")
        if seed is not None:
            self.generator.manual_seed(seed)
        self._state = self.model.initial_state(n_worlds)
        self._prev = torch.full((n_worlds,), -1, dtype=torch.int64)

    @torch.no_grad()
    def act(self, obs: np.ndarray) -> np.ndarray:
        """Actions for one step of every world.

        Args:
            obs: (N, 14) the prey's observations, N as given to `reset`.

        Returns:
            (N,) int64 actions in 0..4.
        """
        if self._state is None or self._prev is None:
            raise RuntimeError("call reset(n_worlds) before act()")
        o = np.asarray(obs, dtype=np.float32)
        if o.shape != (self.n_worlds, OBS_DIM):
            raise ValueError(f"expected observations of shape ({self.n_worlds}, {OBS_DIM}), "
                             f"got {tuple(o.shape)}")
        mean, logvar, features = self._encode(slice(None), o, self._prev.numpy(),
                                              logvar=not self.greedy)
        self.latest_mean = mean.numpy()
        z = mean if self.greedy else self.model.sample(mean, logvar, self.generator)
        logits = self.policy.logits_from(pad_rows(features), pad_rows(z))[:len(o)]
        self._prev = (logits.argmax(-1) if self.greedy else torch.multinomial(
            F.softmax(logits, -1), 1, generator=self.generator)[:, 0])
        return self._prev.numpy().astype(np.int64)

    @torch.no_grad()
    def act_in(self, rows: np.ndarray, obs: np.ndarray, prev: np.ndarray) -> np.ndarray:
        """A greedy agent's actions (R,) in the worlds `rows` alone, their encoder memory
        reading obs (R, 14) with the previous actions prev (R,) (-1 at an episode's start).
        The other worlds' memory stays where it was, so that a caller may bring a world's
        memory up to date (`remember`) only when this agent is about to act in it
        (`detection.step_play`); each row has the bits it has in `act` among all worlds."""
        if not self.greedy:  # a sampling agent's draws depend on every world drawn for
            raise ValueError("act_in needs a greedy agent")
        if self._state is None:
            raise RuntimeError("call reset(n_worlds) before act_in()")
        mean, _, features = self._encode(rows, np.asarray(obs, dtype=np.float32),
                                         np.asarray(prev, dtype=np.int64), logvar=False)
        self.latest_mean = mean.numpy()
        return (self.policy.logits_from(pad_rows(features), pad_rows(mean))[:len(rows)]
                .argmax(-1).numpy().astype(np.int64))

    @torch.no_grad()
    def remember(self, rows: np.ndarray, obs: np.ndarray, prev: np.ndarray) -> None:
        """The encoder memory of the worlds `rows` reads S steps, obs (S, R, 14) with the
        previous actions prev (S, R), in one GRU call: the bits of S steps of `act` (a GRU run
        over a sequence rounds as it does step by step, on MIN_ROWS rows or more)."""
        if self._state is None:
            raise RuntimeError("call reset(n_worlds) before remember()")
        s, r = np.shape(prev)
        obs = np.asarray(obs, dtype=np.float32).reshape(s * r, OBS_DIM)
        if _feature_loops is not None:
            inputs = _embedding_in_c(self.model.features.half_size, obs,
                                     np.reshape(prev, -1))[0].reshape(s, r, -1)
        else:
            inputs = _embed_inputs(self.model.features.numpy(obs).reshape(s, r, FEATURE_DIM),
                                   np.asarray(prev))
        state = self.model.encoder_state(pad_rows(inputs, 1), pad_rows(self._state[:, rows], 1))
        self._state[:, rows] = state[:, :r]

    def _encode(self, rows: np.ndarray | slice, obs: np.ndarray, prev: np.ndarray, *,
                logvar: bool) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor]:
        """One encoder step of the worlds `rows` (R of them) on obs (R, 14) and prev (R,),
        their memory updated: mean (R, L), log-variance (R, L) (None without `logvar`) and
        the policy's features (R, 52). The networks run on MIN_ROWS rows at least
        (`learning.networks.MIN_ROWS`)."""
        inputs, features = _inputs(self.model, self.policy, obs, prev)
        mean, log_var, state = self.model.encode_step_from(
            pad_rows(inputs, 1), pad_rows(self._state[:, rows], 1), logvar=logvar)
        r = len(obs)
        self._state[:, rows] = state[:, :r]
        return mean[:r], None if log_var is None else log_var[:r], features

    def fork(self, worlds: np.ndarray) -> None:
        """Add copies of `worlds` after the current ones, as if they had been played there
        from the start (their encoder memory and previous action, bit for bit): worlds forked
        mid-episode from them go on with an agent that remembers their past."""
        if self._state is None or self._prev is None:
            raise RuntimeError("call reset(n_worlds) before fork()")
        rows = torch.as_tensor(np.asarray(worlds, dtype=np.int64))
        self._state = torch.cat([self._state, self._state[:, rows]], dim=1)
        self._prev = torch.cat([self._prev, self._prev[rows]])

    @torch.no_grad()
    def reconstruct(self, prey_obs: np.ndarray, prey_actions: np.ndarray) -> Reconstruction:
        """Reconstruct the predators' actions and observations over a whole episode.

        The encoder runs over the episode from its start (o_t with the previous action
        a_{t-1}); each step is decoded from the mean of q(z | phi_{0..t}), so the result is
        deterministic and does not touch the agent's acting state.

        Args:
            prey_obs: (T, 14) the prey's observations o_0..o_{T-1}, o_t before step t.
            prey_actions: (T,) the prey's actions a_0..a_{T-1}.

        Returns:
            The decoded action probabilities, most probable actions and observations.
        """
        o = torch.as_tensor(np.asarray(prey_obs, dtype=np.float32))
        a = torch.as_tensor(np.asarray(prey_actions, dtype=np.int64))
        if o.ndim != 2 or o.shape[1] != OBS_DIM or a.shape != (o.shape[0],):
            raise ValueError(f"expected (T, {OBS_DIM}) observations and (T,) actions, got "
                             f"{tuple(o.shape)} and {tuple(a.shape)}")
        prev = torch.cat([torch.full((1,), -1, dtype=torch.int64), a[:-1]])
        mean, _, _ = self.model.encode(o.unsqueeze(1), prev.unsqueeze(1),
                                       self.model.initial_state(1))
        obs, logits = self.model.decode(mean[:, 0])
        probs = F.softmax(logits, -1)
        return Reconstruction(
            action_probs=probs.numpy(),
            actions=probs.argmax(-1).numpy().astype(np.int64),
            observations=(obs * self.model.half_size).numpy(),
        )
