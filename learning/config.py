"""The hyper-parameters of training one library pair (pi_i, x_i) against one opponent tau_i."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
from typing import Any

from learning.networks import ModelConfig


@dataclass(frozen=True)
class TrainConfig:
    """Everything that decides what `learning.train.train` computes (stored in the manifest)."""

    opponent: str = "vertical"
    """The predators' policy tau_i to train against (a registered name: `sim.opponents`)."""
    seed: int = 0
    """Run seed: weights, sampling, the VAE's noise and every world layout derive from it."""
    num_envs: int = 64
    """Worlds stepped together; one update uses num_envs * rollout_steps transitions."""
    total_timesteps: int = 8_000_000
    """World steps of experience, rounded up to whole batches of num_envs episodes (against
    `vertical`, on 512 held-out episodes: 8.63 mean reward after 4M steps, 8.97 after 6M and
    9.10 after 8M)."""
    rollout_steps: int = 10
    """Steps per world between updates; must divide the episode length (100)."""
    gamma: float = 0.99
    """Discount factor of equation (5)."""
    gae_lambda: float = 0.95
    """GAE lambda of the advantage and value target (0: the one-step target of eq. (5))."""
    ent_coef: float = 0.02
    """Entropy weight beta of equation (5)."""
    vf_coef: float = 1.0
    """Extra weight of the value term 0.5 * (target - V)^2 (1.0 is equation (5) as written)."""
    reward_scale: float = 0.1
    """Rewards are multiplied by this before the A2C loss (curves report unscaled rewards)."""
    normalize_advantages: bool = True
    """Standardise the advantages of each update to zero mean and unit variance."""
    policy_lr: float = 1e-3
    """Adam learning rate of the actor-critic."""
    vae_lr: float = 1e-3
    """Adam learning rate of the opponent model (its own optimiser, paper section 3.1)."""
    anneal_lr: bool = True
    """Decay both learning rates linearly to zero over the run (CleanRL's default)."""
    adam_eps: float = 1e-5
    """Adam epsilon of both optimisers."""
    max_grad_norm: float = 0.5
    """Gradient norm clip of each network, applied separately."""
    mmd_lambda: float = 1.0
    """lambda of equation (4): the weight of MMD^2(q(z), N(0, I))."""
    mmd_bandwidths: tuple[float, ...] = (1.0, 2.0, 4.0, 8.0)
    """Widths of the summed RBF kernels of the MMD (units of z)."""
    mmd_samples: int = 128
    """Encoder samples (and as many prior samples) per MMD estimate."""
    obs_coef: float = 1.0
    """Weight of the predator-observation MSE in the opponent model's loss."""
    action_coef: float = 3.0
    """Weight of the predator-action cross-entropy in the opponent model's loss (the actions
    are what the detectors read: with 3.0, x_2 reconstructed 0.81 of them against 0.76 with
    1.0, at 3M steps and latent_dim 16)."""
    checkpoint_every: int = 50
    """Batches of episodes between checkpoints (when a checkpoint path is given)."""
    torch_threads: int = 1
    """torch.set_num_threads for the run (1: results do not depend on the machine's cores)."""
    model: ModelConfig = field(default_factory=ModelConfig)
    """Sizes of the networks."""

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict (tuples become lists)."""
        d = asdict(self)
        d["mmd_bandwidths"] = list(self.mmd_bandwidths)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TrainConfig:
        """Inverse of `to_dict`; a ValueError names any unknown field."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"unknown training config fields: {', '.join(unknown)}")
        d = dict(d)
        if "model" in d:
            model = d["model"]
            model_known = {f.name for f in fields(ModelConfig)}
            if not isinstance(model, dict) or set(model) - model_known:
                raise ValueError(f"bad model config: {model!r}")
            d["model"] = ModelConfig(**model)
        if "mmd_bandwidths" in d:
            d["mmd_bandwidths"] = tuple(float(h) for h in d["mmd_bandwidths"])
        return cls(**d)
