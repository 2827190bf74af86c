"""The networks of one library pair: the response policy pi_i and the opponent model x_i.

Figure 2 of the paper: a VAE (the opponent model) encodes the prey's own local trajectory phi_1
into a latent z; its decoder reconstructs each predator's observation and action from z. A
separate A2C actor-critic acts on (o, z). The two are trained together with separate
optimisers, and the policy detaches z, so no loss of the policy ever reaches the VAE's weights.

Both modules take raw prey observations (N, 14) in metres and normalise them inside by the
world's `half_size` (constants of the world, no learned statistics).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import Tensor, nn
from torch.nn import functional as F

from learning.infra.processes import torch_threads
from sim.actions import N_ACTIONS
from sim.config import DEFAULT_CONFIG, WorldConfig
from sim.physics import N_OBSTACLES, N_PREDATORS
from sim.scenario import (
    OBS_DIM,
    PREDATOR_OBS_DIM,
    PREY_POSITION,
    obstacle_positions,
    predator_positions,
)

FEATURE_DIM = OBS_DIM + 2 * N_PREDATORS + N_PREDATORS + 2 * N_OBSTACLES
"""Width of `ObservationFeatures`' output: 14 + 6 + 3 + 4 = 27."""

PROXIMITY_DIM = 5 * N_PREDATORS + 4 + 3 * N_OBSTACLES
"""Width of what `PolicyFeatures` appends: 15 (predators) + 4 (walls) + 6 (obstacles) = 25."""

POLICY_FEATURE_DIM = FEATURE_DIM + PROXIMITY_DIM
"""Width of `PolicyFeatures`' output: 27 + 25 = 52."""

LOGVAR_RANGE = (-10.0, 4.0)
"""The encoder's log-variance is clamped to this range (numerical safety of exp)."""


@dataclass(frozen=True)
class ModelConfig:
    """Sizes of the policy and opponent-model networks (stored in the library's manifest)."""

    policy_hidden: int = 128
    """Width of each of the two hidden layers of the actor and of the critic."""
    embed_dim: int = 64
    """Width of the encoder's per-step embedding of (observation, previous action)."""
    encoder_hidden: int = 64
    """Hidden size of the encoder's GRU."""
    latent_dim: int = 16
    """Dimension of the latent z of the opponent model (8 held too little of the three
    predators' state: x_2 reconstructed 0.76 of the actions at 16 and 0.75 at 8, 3M steps)."""
    decoder_hidden: int = 128
    """Width of each of the two hidden layers of the decoder."""

    def to_dict(self) -> dict[str, int]:
        """The sizes as a JSON-ready dict."""
        return asdict(self)


class ObservationFeatures(nn.Module):
    """Fixed (not learned) features of a prey observation, in units of the arena's half size.

    Output, per observation: the 14 raw numbers / half_size; each predator's offset from the prey
    (6, zero when the predator is not seen); whether each predator is seen (3, 1.0 or 0.0); each
    obstacle's offset from the prey (4). A predator is unseen when its coordinates lie outside the
    arena (the world writes `mask_value` there).

    Args:
        world: the world's constants.
    """

    def __init__(self, world: WorldConfig = DEFAULT_CONFIG) -> None:
        super().__init__()
        self.half_size = float(world.half_size)

    def forward(self, obs: Tensor) -> Tensor:
        """(..., 14) observations in metres -> (..., FEATURE_DIM) features."""
        scaled = obs / self.half_size
        prey = scaled[..., PREY_POSITION]
        predators = predator_positions(scaled)
        obstacles = obstacle_positions(scaled)
        seen = (predators.abs() <= 1.0).all(-1).to(obs.dtype)
        predator_offsets = (predators - prey.unsqueeze(-2)) * seen.unsqueeze(-1)
        obstacle_offsets = obstacles - prey.unsqueeze(-2)
        return torch.cat([scaled, predator_offsets.flatten(-2), seen,
                          obstacle_offsets.flatten(-2)], dim=-1)

    def numpy(self, obs: np.ndarray) -> np.ndarray:
        """`forward` of (N, 14) float32 observations, in numpy and bit for bit: the same float32
        operations (each correctly rounded in both libraries) without torch's per-call cost,
        which is most of an agent's step on a few rows (`learning.agent.Agent.act`)."""
        n = len(obs)
        scaled = obs / np.float32(self.half_size)
        prey = scaled[:, np.newaxis, PREY_POSITION]
        predators = predator_positions(scaled)
        seen = (np.abs(predators) <= 1.0).all(-1).astype(np.float32)
        out = np.empty((n, FEATURE_DIM), dtype=np.float32)
        out[:, :OBS_DIM] = scaled
        out[:, 14:20] = ((predators - prey) * seen[:, :, np.newaxis]).reshape(n, -1)
        out[:, 20:23] = seen
        out[:, 23:27] = (obstacle_positions(scaled) - prey).reshape(n, -1)
        return out


class PolicyFeatures(ObservationFeatures):
    """`ObservationFeatures` followed by how close the bodies around the prey are (the policy's
    input; the opponent model keeps the plain features).

    A body at centre distance d from the prey has closeness c = max(0, 1 - d / vision_radius):
    1 at the prey's centre, 0 at the edge of its sight and beyond. Appended (25 numbers):

    * the seen predators sorted nearest first: c, the unit direction from the prey (2) and c
      times it (2); zeros for an unseen predator (15);
    * c of the four walls' faces, at +x, +y, -x, -y (distance from the prey's centre) (4);
    * each obstacle's c (2), and c times its unit direction (4).

    Why: on the offsets alone, a policy trained 2M steps against `vertical` ran into a predator it
    could see and pushed it for ten steps (5.97 mean reward, 0.71 of the episodes untouched);
    with these features, the same training reached 8.38 (0.91). Sorting puts the nearest
    predator in the same slot whichever predator it is, so one reaction is learned, not three.

    Args:
        world: the world's constants.
    """

    def __init__(self, world: WorldConfig = DEFAULT_CONFIG) -> None:
        super().__init__(world)
        self.reach = float(world.vision_radius) / self.half_size  # in units of half_size

    def _closeness(self, distance: Tensor) -> Tensor:
        return (1.0 - distance / self.reach).clamp(min=0.0)

    def forward(self, obs: Tensor) -> Tensor:
        """(..., 14) observations in metres -> (..., POLICY_FEATURE_DIM) features."""
        base = super().forward(obs)
        offsets = base[..., 14:20].unflatten(-1, (N_PREDATORS, 2))
        seen = base[..., 20:23]
        distance = offsets.norm(dim=-1).clamp(min=1e-6)
        close = self._closeness(distance) * seen
        unit = offsets / distance.unsqueeze(-1)  # zero for an unseen one: its offset is zero
        order = torch.argsort(close, dim=-1, descending=True, stable=True)
        close = close.gather(-1, order).unsqueeze(-1)
        unit = unit.gather(-2, order.unsqueeze(-1).expand(*order.shape, 2))
        predators = torch.cat([close, unit, close * unit], dim=-1).flatten(-2)
        prey = base[..., PREY_POSITION]  # the features start with the scaled observation
        walls = self._closeness(torch.cat([1.0 - prey, 1.0 + prey], dim=-1))
        obstacles = base[..., 23:27].unflatten(-1, (N_OBSTACLES, 2))
        gap = obstacles.norm(dim=-1).clamp(min=1e-6)
        obstacle_close = self._closeness(gap)
        obstacle_dirs = obstacles / gap.unsqueeze(-1) * obstacle_close.unsqueeze(-1)
        return torch.cat([base, predators, walls, obstacle_close, obstacle_dirs.flatten(-2)],
                         dim=-1)

    def numpy(self, obs: np.ndarray) -> np.ndarray:
        """`forward` of (N, 14) float32 observations, in numpy and bit for bit (see
        `ObservationFeatures.numpy`)."""
        return self.extend_numpy(super().numpy(obs))

    def extend_numpy(self, base: np.ndarray) -> np.ndarray:
        """(N, FEATURE_DIM) `ObservationFeatures.numpy` -> `forward`'s (N, POLICY_FEATURE_DIM)
        features, bit for bit. The distances stay torch's own `vector_norm` (it may fuse the
        multiply-add); every other operation is an elementwise float32 one, a stable sort or a
        copy, which numpy computes exactly as torch does."""
        n = len(base)
        offsets = base[:, 14:20].reshape(n, N_PREDATORS, 2)
        obstacles = base[:, 23:27].reshape(n, N_OBSTACLES, 2)
        bodies = torch.from_numpy(np.concatenate([offsets, obstacles], axis=1))
        distance = np.maximum(torch.linalg.vector_norm(bodies, 2, [-1]).numpy(),
                              np.float32(1e-6))
        prey = base[:, PREY_POSITION]
        one = np.float32(1.0)
        close_all = np.maximum(one - np.concatenate([distance, one - prey, one + prey], axis=1)
                               / np.float32(self.reach), np.float32(0.0))
        close = close_all[:, :N_PREDATORS] * base[:, 20:23]
        unit = offsets / distance[:, :N_PREDATORS, np.newaxis]
        order = np.argsort(-close, axis=-1, kind="stable")  # descending, ties in index order
        rows = np.arange(n)[:, np.newaxis]
        close, unit = close[rows, order][:, :, np.newaxis], unit[rows, order]
        out = np.empty((n, POLICY_FEATURE_DIM), dtype=np.float32)
        out[:, :FEATURE_DIM] = base
        predators = out[:, 27:42].reshape(n, N_PREDATORS, 5)
        predators[:, :, :1], predators[:, :, 1:3], predators[:, :, 3:] = close, unit, close * unit
        obstacle_close = close_all[:, N_PREDATORS:N_PREDATORS + N_OBSTACLES]
        out[:, 42:46] = close_all[:, N_PREDATORS + N_OBSTACLES:]
        out[:, 46:48] = obstacle_close
        out[:, 48:52] = (obstacles / distance[:, N_PREDATORS:, np.newaxis]
                         * obstacle_close[:, :, np.newaxis]).reshape(n, -1)
        return out


MIN_ROWS = 8
"""Every network call made while playing (acting, reconstructing, the move and sighting models)
runs on at least this many rows, the missing ones zeros (`pad_rows`): PyTorch's CPU kernels
round a row of a small batch otherwise than the same row in a wider batch (torch 2.13 on one
thread: batches of 1 to 3 rows on this project's AVX2 machine, where 4 to 700 rows agree bit
for bit; below 6 rows on another machine), so without it a world's numbers
would depend on how many worlds share its batch. A layer of one output (the critic's last,
which only the search runs while playing) rounds the rows past the call's last multiple of 4
otherwise than the rest, so its calls run on multiples of 4 rows (`pad_rows(multiple=4)`)."""


def pad_rows(x: Tensor, dim: int = 0, rows: int = MIN_ROWS, multiple: int = 1) -> Tensor:
    """`x` with zero rows appended along `dim` up to `rows` of them and to a multiple of
    `multiple` (`x` itself if it has as many; 4 for a network of one output, see MIN_ROWS):
    slice the call's output back to x's rows."""
    n = x.shape[dim]
    rows = max(rows, -(-n // multiple) * multiple)
    if n >= rows:
        return x
    shape = list(x.shape)
    shape[dim] = rows - n
    return torch.cat([x, x.new_zeros(shape)], dim=dim)


def run_layers(layers: nn.Sequential, x: Tensor) -> Tensor:
    """`layers(x)` for a Sequential of Linear, Tanh and ReLU modules, bit for bit: the same
    kernels those modules' forwards call, without nn.Module's per-call dispatch, which costs
    more than the kernels on a few rows. Hooks of those modules are not run; any other module
    is called as usual."""
    for layer in layers:
        if type(layer) is nn.Linear:
            x = F.linear(x, layer.weight, layer.bias)
        elif type(layer) is nn.Tanh:
            x = torch.tanh(x)
        elif type(layer) is nn.ReLU and not layer.inplace:
            x = torch.relu(x)
        else:
            x = layer(x)
    return x


def _layer(n_in: int, n_out: int, std: float = math.sqrt(2.0)) -> nn.Linear:
    """A linear layer with orthogonal weights of gain `std` and zero bias (CleanRL's init)."""
    layer = nn.Linear(n_in, n_out)
    nn.init.orthogonal_(layer.weight, std)
    nn.init.zeros_(layer.bias)
    return layer


class ActorCritic(nn.Module):
    """The response policy pi(a | o, z) and its critic V(o, z): two separate tanh MLPs on
    `PolicyFeatures` of o and on z.

    `forward` detaches z, so the A2C loss can never send gradients into the opponent model that
    produced it (paper, section 3.1).

    Args:
        config: network sizes.
        world: the world's constants (for the observation normalisation).
    """

    def __init__(self, config: ModelConfig, world: WorldConfig = DEFAULT_CONFIG) -> None:
        super().__init__()
        self.features = PolicyFeatures(world)
        n_in = POLICY_FEATURE_DIM + config.latent_dim
        h = config.policy_hidden
        self.actor = nn.Sequential(_layer(n_in, h), nn.Tanh(), _layer(h, h), nn.Tanh(),
                                   _layer(h, N_ACTIONS, std=0.01))
        self.critic = nn.Sequential(_layer(n_in, h), nn.Tanh(), _layer(h, h), nn.Tanh(),
                                    _layer(h, 1, std=1.0))

    def forward(self, obs: Tensor, z: Tensor) -> tuple[Tensor, Tensor]:
        """Policy logits and state value.

        Args:
            obs: (..., 14) prey observations (m).
            z: (..., latent_dim) latent of the opponent model (detached here).

        Returns:
            logits (..., 5) and values (...).
        """
        x = self._inputs(obs, z)
        return self.actor(x), self.critic(x).squeeze(-1)

    def logits(self, obs: Tensor, z: Tensor) -> Tensor:
        """Policy logits alone (acting needs no value): `forward(obs, z)[0]`, bit for bit."""
        return self.actor(self._inputs(obs, z))

    def logits_from(self, features: Tensor, z: Tensor) -> Tensor:
        """`logits(obs, z)` from the `PolicyFeatures` of obs, bit for bit (`run_layers`)."""
        return run_layers(self.actor, torch.cat([features, z.detach()], dim=-1))

    def _inputs(self, obs: Tensor, z: Tensor) -> Tensor:
        return torch.cat([self.features(obs), z.detach()], dim=-1)


class OpponentModel(nn.Module):
    """The opponent model x_i: a VAE from the prey's local trajectory to the predators' view.

    Encoder q(z | phi_1): at step t it embeds the prey's observation o_t and its previous action
    a_{t-1} (one-hot; all zeros at the first step of an episode), runs a GRU over the episode so
    far and maps the GRU state to the mean and log-variance of a diagonal Gaussian over z.
    Decoder p(phi_-1 | z): an MLP from z to each of the three predators' observation at step t
    (14 numbers each, regression, in units of half_size) and action at step t (5 logits each).

    Args:
        config: network sizes.
        world: the world's constants (for the observation normalisation).
    """

    def __init__(self, config: ModelConfig, world: WorldConfig = DEFAULT_CONFIG) -> None:
        super().__init__()
        self.config = config
        self.half_size = float(world.half_size)
        self.features = ObservationFeatures(world)
        self.embed = nn.Sequential(_layer(FEATURE_DIM + N_ACTIONS, config.embed_dim), nn.ReLU())
        self.gru = nn.GRU(config.embed_dim, config.encoder_hidden)
        self.mean = _layer(config.encoder_hidden, config.latent_dim, std=1.0)
        self.logvar = _layer(config.encoder_hidden, config.latent_dim, std=0.1)
        h = config.decoder_hidden
        self.decoder = nn.Sequential(_layer(config.latent_dim, h), nn.ReLU(), _layer(h, h),
                                     nn.ReLU())
        self.obs_head = _layer(h, N_PREDATORS * PREDATOR_OBS_DIM, std=1.0)
        self.action_head = _layer(h, N_PREDATORS * N_ACTIONS, std=0.01)

    def initial_state(self, n: int) -> Tensor:
        """(1, n, encoder_hidden) zero GRU state for n trajectories at the start of an episode."""
        return torch.zeros(1, n, self.config.encoder_hidden)

    def normalise(self, predator_obs: Tensor) -> Tensor:
        """Predator observations in metres -> the decoder's units (divided by half_size)."""
        return predator_obs / self.half_size

    def embed_inputs(self, features: Tensor, prev_actions: Tensor) -> Tensor:
        """(..., FEATURE_DIM) `ObservationFeatures` and (...) previous actions -> the
        embedding's (..., FEATURE_DIM + 5) input: the features and the one-hot previous action
        (all zeros where it is -1)."""
        one_hot = F.one_hot(prev_actions.clamp(min=0), N_ACTIONS).to(features.dtype)
        one_hot = one_hot * (prev_actions >= 0).unsqueeze(-1).to(features.dtype)
        return torch.cat([features, one_hot], dim=-1)

    def _inputs(self, obs: Tensor, prev_actions: Tensor) -> Tensor:
        return self.embed(self.embed_inputs(self.features(obs), prev_actions))

    def encode(
        self, obs: Tensor, prev_actions: Tensor, state: Tensor
    ) -> tuple[Tensor, Tensor, Tensor]:
        """Run the encoder over T steps of N trajectories.

        Args:
            obs: (T, N, 14) prey observations (m).
            prev_actions: (T, N) int64 the prey's previous actions; -1 where there is none.
            state: (1, N, encoder_hidden) GRU state before the first of the T steps.

        Returns:
            mean (T, N, latent), log-variance (T, N, latent), GRU state after the last step.
        """
        out, state = self.gru(self._inputs(obs, prev_actions), state)
        logvar = self.logvar(out).clamp(*LOGVAR_RANGE)
        return self.mean(out), logvar, state

    def encode_step(
        self, obs: Tensor, prev_actions: Tensor, state: Tensor
    ) -> tuple[Tensor, Tensor, Tensor]:
        """One encoder step: (N, 14), (N,), (1, N, H) -> mean (N, L), log-var (N, L), state."""
        mean, logvar, state = self.encode(obs.unsqueeze(0), prev_actions.unsqueeze(0), state)
        return mean[0], logvar[0], state

    def encode_step_from(
        self, inputs: Tensor, state: Tensor, *, logvar: bool = True
    ) -> tuple[Tensor, Tensor | None, Tensor]:
        """`encode_step` from the step's (1, N, FEATURE_DIM + 5) `embed_inputs`, bit for bit,
        calling the kernels of the modules directly (`run_layers`; the GRU's own `torch.gru`).

        Returns:
            mean (N, L), log-variance (N, L) (None when `logvar` is false: greedy acting does
            not read it) and the GRU state after the step.
        """
        out, state = self._gru(inputs, state)
        mean = F.linear(out, self.mean.weight, self.mean.bias)[0]
        if not logvar:
            return mean, None, state
        log_var = F.linear(out, self.logvar.weight, self.logvar.bias).clamp(*LOGVAR_RANGE)
        return mean, log_var[0], state

    def encoder_state(self, inputs: Tensor, state: Tensor) -> Tensor:
        """The GRU state (1, N, H) after the S steps of (S, N, FEATURE_DIM + 5) `embed_inputs`
        from `state`, with the kernels of `encode_step_from`."""
        return self._gru(inputs, state)[1]

    def _gru(self, inputs: Tensor, state: Tensor) -> tuple[Tensor, Tensor]:
        gru = self.gru
        return torch.gru(run_layers(self.embed, inputs), state, gru._flat_weights, gru.bias,
                         gru.num_layers, float(gru.dropout), gru.training, gru.bidirectional,
                         gru.batch_first)

    @staticmethod
    def sample(mean: Tensor, logvar: Tensor, generator: torch.Generator) -> Tensor:
        """Reparameterised sample z = mean + exp(logvar / 2) * eps, eps ~ N(0, I) from generator."""
        eps = torch.randn(mean.shape, generator=generator, dtype=mean.dtype)
        return mean + torch.exp(0.5 * logvar) * eps

    def decode(self, z: Tensor) -> tuple[Tensor, Tensor]:
        """(..., latent) -> predator observations (..., 3, 14) in units of half_size and action
        logits (..., 3, 5)."""
        h = self.decoder(z)
        obs = self.obs_head(h).unflatten(-1, (N_PREDATORS, PREDATOR_OBS_DIM))
        logits = self.action_head(h).unflatten(-1, (N_PREDATORS, N_ACTIONS))
        return obs, logits

    def decode_actions(self, z: Tensor) -> Tensor:
        """`decode(z)[1]`, bit for bit, without the observation head (a fifth of the
        decoder's work), which detection does not read."""
        h = run_layers(self.decoder, z)
        return F.linear(h, self.action_head.weight, self.action_head.bias).unflatten(
            -1, (N_PREDATORS, N_ACTIONS))


def build_models(
    config: ModelConfig, world: WorldConfig = DEFAULT_CONFIG, *, seed: int = 0
) -> tuple[ActorCritic, OpponentModel]:
    """A freshly initialised (policy, opponent model) pair, its weights drawn from `seed` only.

    The global torch generator is forked for the initialisation and restored afterwards, so the
    caller's random state is neither used nor changed. The initialisation runs on one thread:
    orthogonal init's QR rounds differently on 1 and 2 threads at the default sizes.
    """
    with torch.random.fork_rng(devices=[]), torch_threads(1):
        torch.manual_seed(seed)
        policy = ActorCritic(config, world)
        model = OpponentModel(config, world)
    return policy, model
