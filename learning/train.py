"""Offline stage (Algorithm 1, learning part): train pi_i and x_i together against tau_i.

One readable loop in the style of CleanRL's A2C. Per batch of episodes, every world of a
`VectorPredatorPrey` is reset with a seed derived from the run seed, and each episode is cut
into rollouts of `rollout_steps` steps. After each rollout

1. the opponent model x_i (VAE) is updated on the rollout: its GRU re-runs over the prey's
   trajectory from the state it had at the rollout's start (truncated back-propagation through
   time), decodes each step's sample z into the predators' observations and actions, and steps
   its own Adam on reconstruction + lambda * MMD^2 (equation (4));
2. the response policy pi_i is updated with A2C (equation (5), GAE targets) on the same
   transitions and the z it acted with, with its own Adam.

Randomness: weights from `build_models(seed=...)`; action and z sampling from one
`torch.Generator`, the VAE's noise and MMD prior samples from another; world layouts from seeds
derived per batch. All derive from `TrainConfig.seed` and the opponent (`sim.opponents.seed_key`),
so a run repeated with the same config is bit-identical, and a run resumed from a checkpoint
continues exactly as if it had not stopped.
"""

from __future__ import annotations

import copy
import math
import os
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.nn import functional as F
from torch.nn.utils import clip_grad_norm_
from tqdm.auto import tqdm

from learning.config import TrainConfig
from learning.infra.cluster import ray_tasks
from learning.infra.files import atomic_path
from learning.infra.processes import worker_pool
from learning.library import Library, TrainedPair
from learning.losses import a2c_loss, gae, vae_loss
from learning.networks import build_models
from sim.config import DEFAULT_CONFIG, WorldConfig
from sim.opponents import OPPONENT_NAMES, opponent, seed_key
from sim.plugins import load_plugins
from sim.vector import VectorPredatorPrey
from sim.worlds import check_opponents

CHECKPOINT_VERSION = 1

# Purposes of the streams derived from the run seed (see `derive_seed`).
_INIT, _ACT, _VAE, _WORLDS = range(4)


def derive_seed(seed: int, *key: int) -> int:
    """A 63-bit seed derived from a run seed and a key path (numpy's SeedSequence)."""
    state = np.random.SeedSequence(seed, spawn_key=tuple(key)).generate_state(2, np.uint32)
    return (int(state[0]) << 31 | int(state[1])) & (2**63 - 1)


def world_seeds(seed: int, opponent: str, batch: int, num_envs: int) -> list[int]:
    """Seeds of the num_envs worlds of training batch `batch` of the run (seed, opponent)."""
    sequence = np.random.SeedSequence(seed, spawn_key=(seed_key(opponent), _WORLDS, batch))
    return [int(s) for s in sequence.generate_state(num_envs, np.uint32)]


WARM_STARTS = ("copy", "kickstart")
"""The ways a run can begin from an old pair (`WarmStart.method`)."""


@dataclass(frozen=True)
class WarmStart:
    """How a run begins from an old pair (`Trainer(start=...)`); ignored without a start."""

    method: str = "copy"
    """"copy": the policy and the opponent model begin as the old pair's weights (theta_0 =
    theta_old), the optimisers afresh. "kickstart": Kickstarting (Schmitt et al. 2018,
    "Kickstarting Deep Reinforcement Learning", arXiv:1803.03835): the policy and critic begin
    as the seeded initialisation of a cold start, the opponent model as the old pair's weights,
    and the old pair is a frozen teacher: each policy update minimises

        L_A2C(theta) + lambda_k(t) * mean_s H(pi_T(. | s) || pi_theta(. | s)),
        H(p || q) = -sum_a p(a) log q(a),

    on the student's own transitions s = (o, z) (the paper's equation (2) with the A2C loss as
    L_RL), pi_T the old policy given the mean of its own opponent model's q(z | o_<=t, a_<t)
    (frozen, its GRU run over the same episodes: no random draw), t the world steps of
    experience before the update."""
    kickstart_lambda: float = 1.0
    """lambda_k(0), the distillation weight at the start (the A2C policy term, with
    standardised advantages, is of order 1)."""
    kickstart_steps: int = 1_000_000
    """World steps over which lambda_k decays linearly to 0:
    lambda_k(t) = kickstart_lambda * max(0, 1 - t / kickstart_steps) (the paper anneals
    lambda_k to 0 so the student ends on its own RL loss alone)."""

    def __post_init__(self) -> None:
        if self.method not in WARM_STARTS:
            raise ValueError(f"unknown warm start {self.method!r}; known: "
                             f"{', '.join(WARM_STARTS)}")
        if not (math.isfinite(self.kickstart_lambda) and self.kickstart_lambda >= 0):
            raise ValueError(f"kickstart_lambda must be a finite number >= 0, got "
                             f"{self.kickstart_lambda!r}")
        if self.kickstart_steps < 1:
            raise ValueError(f"kickstart_steps must be at least 1, got {self.kickstart_steps!r}")

    def weight(self, t: int) -> float:
        """lambda_k(t) at t world steps of experience (0 for "copy")."""
        if self.method != "kickstart":
            return 0.0
        return self.kickstart_lambda * max(0.0, 1.0 - t / self.kickstart_steps)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass(frozen=True)
class StepRecord:
    """One step of every training world, as given to observers."""

    batch: int
    """Index of the batch of episodes."""
    t: int
    """Step within the episode (0-based)."""
    obs: np.ndarray
    """(N, 14) the prey's observations before the step."""
    actions: np.ndarray
    """(N,) the prey's actions."""
    rewards: np.ndarray
    """(N,) the rewards of the step."""
    predator_actions: np.ndarray
    """(N, 3) the predators' actions during the step."""
    opponent: str
    """The predators' policy."""
    positions: np.ndarray
    """(N, 6, 2) true positions after the step: prey, predators 0-2, obstacles 0-1 (m)."""
    collisions: np.ndarray
    """(N, 3) which predators touched the prey during the step."""
    vision: np.ndarray
    """(N, 3) which predators the prey sees after the step."""


@dataclass(frozen=True)
class BatchRecord:
    """Summary of one batch of num_envs episodes (one point of the learning curve)."""

    batch: int
    """Index of the batch of episodes (0-based)."""
    timesteps: int
    """World steps of experience so far, this batch included."""
    mean_return: float
    """Mean episodic reward over the batch's worlds (unscaled)."""
    policy_loss: float
    """Mean A2C policy term over the batch's updates."""
    value_loss: float
    """Mean A2C value term (in scaled reward units)."""
    entropy: float
    """Mean policy entropy (nats)."""
    obs_mse: float
    """Mean VAE observation MSE (units of half_size)."""
    action_ce: float
    """Mean VAE action cross-entropy (nats)."""
    mmd2: float
    """Mean MMD^2 of q(z) against N(0, I)."""
    action_accuracy: float
    """Fraction of predator actions the decoder's argmax got right during the updates."""
    wall_s: float
    """Seconds of training so far (over resumptions)."""


class Observer:
    """Receives training data; subclass and override what you need (all no-ops here)."""

    def on_step(self, step: StepRecord) -> None:
        """Called after every step of the worlds."""

    def on_batch(self, record: BatchRecord) -> None:
        """Called after every batch of episodes."""


@dataclass
class _Rollout:
    obs: torch.Tensor  # (T, N, 14)
    prev_actions: torch.Tensor  # (T, N)
    z: torch.Tensor  # (T, N, L)
    actions: torch.Tensor  # (T, N)
    rewards: torch.Tensor  # (T, N)
    predator_obs: torch.Tensor  # (T, N, 3, 14)
    predator_actions: torch.Tensor  # (T, N, 3)
    state: torch.Tensor  # (1, N, H) encoder state before the first step
    next_value: torch.Tensor  # (N,) V(o_T, z_T)


class Trainer:
    """Trains one pair; `run()` does the work, `pair()` packs the result.

    Args:
        config: the hyper-parameters.
        world: the world's constants.
        checkpoint: file to save to every `config.checkpoint_every` batches and at the end;
            when it exists at start, training resumes from it.
        observers: receive per-step and per-batch data.
        progress: show a tqdm progress bar.
        bar_position: line of the progress bar (for several trainers side by side).
        start: a warm start from this pair (trained with the same `ModelConfig`), as
            `warm` says: by default the policy and the opponent model begin as its weights, the
            optimisers afresh; default no start (the seeded initialisation).
        warm: how the run begins from `start` (`WarmStart`; ignored without one).
    """

    def __init__(
        self,
        config: TrainConfig,
        *,
        world: WorldConfig = DEFAULT_CONFIG,
        checkpoint: str | os.PathLike[str] | None = None,
        observers: Sequence[Observer] = (),
        progress: bool = True,
        bar_position: int = 0,
        start: TrainedPair | None = None,
        warm: WarmStart = WarmStart(),
    ) -> None:
        if world.episode_steps % config.rollout_steps:
            raise ValueError(f"rollout_steps {config.rollout_steps} must divide the episode "
                             f"length {world.episode_steps}")
        opponent(config.opponent)  # a clear error for an unknown name
        key = seed_key(config.opponent)
        self.config = config
        self.world = world
        self.checkpoint = None if checkpoint is None else Path(checkpoint)
        self.observers = list(observers)
        self.progress = progress
        self.bar_position = bar_position
        self.policy, self.model = build_models(config.model, world,
                                               seed=derive_seed(config.seed, key, _INIT))
        self.start = None if start is None else start.opponent
        self.warm = None if start is None else warm
        self.teacher: tuple[Any, Any] | None = None  # (pi_T, x_T) of a kickstart
        self._teacher_state: torch.Tensor | None = None
        if start is not None:
            if start.config.model != config.model:
                raise ValueError(f"the warm start {start.opponent!r} has other networks "
                                 "(ModelConfig) than this run")
            if warm.method == "copy":
                self.policy.load_state_dict(start.policy.state_dict())
            else:  # kickstart: a fresh student policy, the old pair as its frozen teacher
                teacher = copy.deepcopy(start.policy).eval(), copy.deepcopy(start.model).eval()
                for net in teacher:
                    net.requires_grad_(False)
                self.teacher = teacher
            self.model.load_state_dict(start.model.state_dict())
        self.policy_opt = torch.optim.Adam(self.policy.parameters(), lr=config.policy_lr,
                                           eps=config.adam_eps)
        self.vae_opt = torch.optim.Adam(self.model.parameters(), lr=config.vae_lr,
                                        eps=config.adam_eps)
        self.act_gen = torch.Generator().manual_seed(derive_seed(config.seed, key, _ACT))
        self.vae_gen = torch.Generator().manual_seed(derive_seed(config.seed, key, _VAE))
        self.envs = VectorPredatorPrey(config.num_envs, opponent=config.opponent, config=world)
        steps_per_batch = config.num_envs * world.episode_steps
        self.n_batches = math.ceil(config.total_timesteps / steps_per_batch)
        self.batch = 0
        self.history: list[BatchRecord] = []
        self.wall_s = 0.0
        self.updates = 0
        self.update_s = 0.0
        if self.checkpoint is not None and self.checkpoint.exists():
            self._restore(self.checkpoint)

    # ----------------------------------------------------------------- rollouts and updates

    @torch.no_grad()
    def _collect(self, obs: np.ndarray, state: torch.Tensor, prev: torch.Tensor, t0: int
                 ) -> tuple[_Rollout, np.ndarray, torch.Tensor, torch.Tensor]:
        """Play rollout_steps steps in every world with the current pi_i and x_i."""
        T, N = self.config.rollout_steps, self.config.num_envs
        buf_obs, buf_prev, buf_z, buf_act, buf_rew, buf_pobs, buf_pact = ([] for _ in range(7))
        start_state = state
        for t in range(T):
            o = torch.from_numpy(obs)
            buf_pobs.append(torch.from_numpy(self.envs.predator_observations()))
            mean, logvar, state = self.model.encode_step(o, prev, state)
            z = self.model.sample(mean, logvar, self.act_gen)
            logits, _ = self.policy(o, z)
            actions = torch.multinomial(F.softmax(logits, -1), 1, generator=self.act_gen)[:, 0]
            next_obs, rewards, _, _, infos = self.envs.step(actions.numpy())
            buf_obs.append(o)
            buf_prev.append(prev)
            buf_z.append(z)
            buf_act.append(actions)
            buf_rew.append(torch.from_numpy(rewards.astype(np.float32)))
            buf_pact.append(torch.from_numpy(infos["predator_actions"].astype(np.int64)))
            if self.observers:
                positions = np.concatenate([self.envs.batch.agent_positions,
                                            self.envs.batch.obstacle_positions], axis=1)
                record = StepRecord(self.batch, t0 + t, obs, actions.numpy(), rewards,
                                    infos["predator_actions"], self.config.opponent, positions,
                                    infos["collisions"], infos["vision"])
                for observer in self.observers:
                    observer.on_step(record)
            obs, prev = next_obs, actions
        o = torch.from_numpy(obs)
        mean, logvar, _ = self.model.encode_step(o, prev, state)
        _, next_value = self.policy(o, self.model.sample(mean, logvar, self.act_gen))
        rollout = _Rollout(torch.stack(buf_obs), torch.stack(buf_prev), torch.stack(buf_z),
                           torch.stack(buf_act), torch.stack(buf_rew), torch.stack(buf_pobs),
                           torch.stack(buf_pact), start_state, next_value)
        assert rollout.obs.shape[:2] == (T, N)
        return rollout, obs, state, prev

    def _update_vae(self, r: _Rollout) -> dict[str, float]:
        """One Adam step of x_i on equation (4)."""
        c = self.config
        mean, logvar, _ = self.model.encode(r.obs, r.prev_actions, r.state)
        z = self.model.sample(mean, logvar, self.vae_gen)
        pred_obs, logits = self.model.decode(z)
        flat = z.reshape(-1, z.shape[-1])
        m = min(c.mmd_samples, len(flat))
        picked = flat[torch.randperm(len(flat), generator=self.vae_gen)[:m]]
        prior = torch.randn(picked.shape, generator=self.vae_gen)
        loss = vae_loss(pred_obs, logits, self.model.normalise(r.predator_obs),
                        r.predator_actions, picked, prior, mmd_lambda=c.mmd_lambda,
                        bandwidths=c.mmd_bandwidths, obs_coef=c.obs_coef,
                        action_coef=c.action_coef)
        self.vae_opt.zero_grad(set_to_none=True)
        loss.total.backward()
        clip_grad_norm_(self.model.parameters(), c.max_grad_norm)
        self.vae_opt.step()
        accuracy = (logits.argmax(-1) == r.predator_actions).float().mean()
        return {"obs_mse": loss.observation_mse.item(), "action_ce": loss.action_ce.item(),
                "mmd2": loss.mmd2.item(), "action_accuracy": accuracy.item()}

    @torch.no_grad()
    def _teacher_probs(self, r: _Rollout) -> torch.Tensor:
        """(T, N, 5) pi_T(. | o, mean of x_T's q(z)) on the rollout, x_T's GRU carried on."""
        policy, model = self.teacher
        mean, _, self._teacher_state = model.encode(r.obs, r.prev_actions, self._teacher_state)
        return F.softmax(policy(r.obs, mean)[0], -1)

    def _update_policy(self, r: _Rollout, t: int = 0) -> dict[str, float]:
        """One Adam step of pi_i on equation (5) (plus a kickstart's distillation term, t the
        world steps of experience before the update)."""
        c = self.config
        logits, values = self.policy(r.obs, r.z)
        advantages, targets = gae(r.rewards * c.reward_scale, values,
                                  r.next_value, gamma=c.gamma, gae_lambda=c.gae_lambda)
        if c.normalize_advantages:
            advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
        loss = a2c_loss(logits, values, r.actions, advantages, targets, ent_coef=c.ent_coef,
                        vf_coef=c.vf_coef)
        total = loss.total
        weight = 0.0 if self.teacher is None else self.warm.weight(t)
        if weight > 0.0:
            cross_entropy = -(self._teacher_probs(r) * F.log_softmax(logits, -1)).sum(-1).mean()
            total = total + weight * cross_entropy
        self.policy_opt.zero_grad(set_to_none=True)
        total.backward()
        clip_grad_norm_(self.policy.parameters(), c.max_grad_norm)
        self.policy_opt.step()
        return {"policy_loss": loss.policy.item(), "value_loss": loss.value.item(),
                "entropy": loss.entropy.item()}

    def _run_batch(self) -> BatchRecord:
        """Play one batch of episodes, updating after every rollout."""
        c, N = self.config, self.config.num_envs
        started = time.perf_counter()
        if c.anneal_lr:
            remaining = 1.0 - self.batch / self.n_batches
            self.policy_opt.param_groups[0]["lr"] = remaining * c.policy_lr
            self.vae_opt.param_groups[0]["lr"] = remaining * c.vae_lr
        obs, _ = self.envs.reset(seed=world_seeds(c.seed, c.opponent, self.batch, N))
        state = self.model.initial_state(N)
        if self.teacher is not None:
            self._teacher_state = self.teacher[1].initial_state(N)
        prev = torch.full((N,), -1, dtype=torch.int64)
        returns = np.zeros(N)
        sums: dict[str, float] = {}
        chunks = self.world.episode_steps // c.rollout_steps
        for k in range(chunks):
            rollout, obs, state, prev = self._collect(obs, state, prev, k * c.rollout_steps)
            returns += rollout.rewards.sum(0).double().numpy()
            tick = time.perf_counter()
            t = (self.batch * self.world.episode_steps + k * c.rollout_steps) * N
            stats = self._update_vae(rollout) | self._update_policy(rollout, t)
            self.update_s += time.perf_counter() - tick
            self.updates += 1
            for key, value in stats.items():
                sums[key] = sums.get(key, 0.0) + value / chunks
        self.wall_s += time.perf_counter() - started
        self.batch += 1
        return BatchRecord(batch=self.batch - 1,
                           timesteps=self.batch * N * self.world.episode_steps,
                           mean_return=float(returns.mean()), wall_s=self.wall_s, **sums)

    def run(self, max_batches: int | None = None) -> Trainer:
        """Train until `n_batches` batches are done (from the checkpoint, if resumed).

        Args:
            max_batches: stop after this many batches in this call (a checkpoint, if any, is
                written when stopping), e.g. to split a run into resumable pieces.
        """
        torch.set_num_threads(self.config.torch_threads)
        stop = self.n_batches if max_batches is None else min(self.n_batches,
                                                              self.batch + max_batches)
        self.policy.train()
        self.model.train()
        bar = tqdm(total=self.n_batches, initial=self.batch, disable=not self.progress,
                   desc=f"train vs {self.config.opponent}", unit="batch", dynamic_ncols=True,
                   position=self.bar_position)
        with bar:
            while self.batch < stop:
                record = self._run_batch()
                self.history.append(record)
                for observer in self.observers:
                    observer.on_batch(record)
                recent = self.history[-10:]
                bar.set_postfix(reward=f"{np.mean([h.mean_return for h in recent]):.1f}",
                                pi=f"{record.policy_loss:.3f}", v=f"{record.value_loss:.3f}",
                                H=f"{record.entropy:.2f}", ce=f"{record.action_ce:.3f}",
                                acc=f"{record.action_accuracy:.2f}", mmd=f"{record.mmd2:.4f}",
                                refresh=False)
                bar.update(1)
                due = self.batch % self.config.checkpoint_every == 0
                if self.checkpoint is not None and (due or self.batch == stop):
                    self.save_checkpoint(self.checkpoint)
        self.policy.eval()
        self.model.eval()
        return self

    # ----------------------------------------------------------------- checkpoints and result

    def save_checkpoint(self, path: str | os.PathLike[str]) -> None:
        """Write everything needed to resume, atomically (temporary file, then rename)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        payload = {
            "version": CHECKPOINT_VERSION,
            "config": self.config.to_dict(),
            "world": self.world.to_dict(),
            "batch": self.batch,
            "policy": self.policy.state_dict(),
            "model": self.model.state_dict(),
            "policy_opt": self.policy_opt.state_dict(),
            "vae_opt": self.vae_opt.state_dict(),
            "act_gen": self.act_gen.get_state(),
            "vae_gen": self.vae_gen.get_state(),
            "history": [asdict(h) for h in self.history],
            "wall_s": self.wall_s,
            "updates": self.updates,
            "update_s": self.update_s,
        }
        if self.start is not None:
            payload["warm"] = self._warm_record()
        with atomic_path(path) as tmp:
            torch.save(payload, tmp)

    def _restore(self, path: Path) -> None:
        payload = _checkpoint_payload(path, self.config, self.world)
        if payload.get("warm") != (None if self.start is None else self._warm_record()):
            raise ValueError(f"checkpoint {path} was written with another warm start")
        self.policy.load_state_dict(payload["policy"])
        self.model.load_state_dict(payload["model"])
        self.policy_opt.load_state_dict(payload["policy_opt"])
        self.vae_opt.load_state_dict(payload["vae_opt"])
        self.act_gen.set_state(payload["act_gen"])
        self.vae_gen.set_state(payload["vae_gen"])
        self.batch = int(payload["batch"])
        self.history = [BatchRecord(**h) for h in payload["history"]]
        self.wall_s = float(payload["wall_s"])
        self.updates = int(payload["updates"])
        self.update_s = float(payload["update_s"])

    def _warm_record(self) -> dict[str, Any]:
        return {"start": self.start, **self.warm.to_dict()}

    def summary(self, points: int = 50) -> dict[str, Any]:
        """JSON-ready summary: the curve averaged into at most `points` blocks, final numbers,
        timing and seeds."""
        curve = []
        if self.history:
            blocks = np.array_split(np.arange(len(self.history)), min(points, len(self.history)))
            for block in blocks:
                rows = [self.history[i] for i in block]
                curve.append({
                    "timesteps": rows[-1].timesteps,
                    "mean_return": float(np.mean([r.mean_return for r in rows])),
                    "action_accuracy": float(np.mean([r.action_accuracy for r in rows])),
                    "entropy": float(np.mean([r.entropy for r in rows])),
                })
        tail = self.history[-max(1, len(self.history) // 10):]
        key = seed_key(self.config.opponent)
        return {
            "batches": self.batch,
            "timesteps": self.batch * self.config.num_envs * self.world.episode_steps,
            "updates": self.updates,
            "wall_s": round(self.wall_s, 3),
            "seconds_per_update": round(self.update_s / max(1, self.updates), 6),
            "final_mean_return": float(np.mean([r.mean_return for r in tail])) if tail else None,
            "final_action_accuracy": (float(np.mean([r.action_accuracy for r in tail]))
                                      if tail else None),
            "seeds": {"run": self.config.seed,
                      "init": derive_seed(self.config.seed, key, _INIT),
                      "act": derive_seed(self.config.seed, key, _ACT),
                      "vae": derive_seed(self.config.seed, key, _VAE),
                      "worlds": "learning.train.world_seeds(run, opponent, batch, num_envs)"},
            "curve": curve,
            "warm_start": self.start,
            "steps_to_9": steps_to_reach(self.history, 9.0),
            **({} if self.start is None else {"warm_start_method": self.warm.to_dict()}),
        }

    def pair(self) -> TrainedPair:
        """The trained pair with this run's config and summary."""
        return TrainedPair(self.config.opponent, self.policy.eval(), self.model.eval(),
                           self.config, self.summary())


def steps_to_reach(history: Sequence[BatchRecord], target: float,
                   window: int = 10) -> int | None:
    """World steps of experience until the mean episodic reward over the last `window` batches
    (64 episodes each by default) first reaches `target`; None if it never does."""
    returns = np.array([r.mean_return for r in history])
    for k in range(max(min(window, len(returns)) - 1, 0), len(returns)):
        if returns[max(0, k + 1 - window):k + 1].mean() >= target:
            return int(history[k].timesteps)
    return None


def _checkpoint_payload(path: Path, config: TrainConfig, world: WorldConfig) -> dict[str, Any]:
    """The checkpoint at `path`, or a one-line ValueError when this run cannot resume from it:
    unreadable, another version, world or training config. The steps count too: the
    learning-rate schedule depends on them, and a pair is labelled with them."""
    try:
        payload = torch.load(path, weights_only=True)
    except Exception as error:
        raise ValueError(f"checkpoint {path} is unreadable: {error}") from None
    if payload.get("version") != CHECKPOINT_VERSION:
        raise ValueError(f"checkpoint {path}: version {payload.get('version')!r}, expected "
                         f"{CHECKPOINT_VERSION}")
    stored = TrainConfig.from_dict(payload["config"])
    if stored.total_timesteps != config.total_timesteps:
        raise ValueError(f"checkpoint {path} belongs to a run of {stored.total_timesteps} steps, "
                         f"not {config.total_timesteps}: resume with those steps, or delete "
                         "the checkpoint to start afresh")
    if stored != config:
        raise ValueError(f"checkpoint {path} was written with another training config")
    if payload["world"] != world.to_dict():
        raise ValueError(f"checkpoint {path} was written in a world with other constants")
    return payload


def check_checkpoints(configs: Sequence[TrainConfig], checkpoints: Sequence[str | None],
                      world: WorldConfig) -> None:
    """Refuse, before any training, a checkpoint that a run of its config cannot resume from
    (`Trainer` would, but only once its pair's turn came)."""
    for config, path in zip(configs, checkpoints, strict=True):
        if path is not None and Path(path).exists():
            _checkpoint_payload(Path(path), config, world)


def train(
    config: TrainConfig,
    *,
    world: WorldConfig = DEFAULT_CONFIG,
    checkpoint: str | os.PathLike[str] | None = None,
    observers: Sequence[Observer] = (),
    progress: bool = True,
    bar_position: int = 0,
    start: TrainedPair | None = None,
    warm: WarmStart = WarmStart(),
) -> TrainedPair:
    """Train one pair (pi_i, x_i) against `config.opponent` (see `Trainer` for the arguments)."""
    return Trainer(config, world=world, checkpoint=checkpoint, observers=observers,
                   progress=progress, bar_position=bar_position, start=start,
                   warm=warm).run().pair()


def _train_worker(config: TrainConfig, world: WorldConfig, checkpoint: str | None,
                  progress: bool, position: int, plugins: tuple[str, ...]
                  ) -> tuple[dict[str, Any], dict[str, Any], dict[str, Any]]:
    load_plugins(plugins)  # a spawned process knows the built-in opponents only
    pair = train(config, world=world, checkpoint=checkpoint, progress=progress,
                 bar_position=position)
    return pair.policy.state_dict(), pair.model.state_dict(), pair.training


def _train_task(world: WorldConfig, config: TrainConfig, checkpoint: str | None,
                plugins: tuple[str, ...]) -> tuple[dict[str, Any], dict[str, Any], dict[str, Any]]:
    """`_train_worker` as a Ray task (`learning.infra.cluster.ray_tasks`), without progress bars."""
    return _train_worker(config, world, checkpoint, False, 0, plugins)


def reusable(library: Library, config: TrainConfig, opponents: Sequence[str],
             world: WorldConfig = DEFAULT_CONFIG) -> list[str]:
    """The opponents whose pair in `library` was trained with exactly `config` (its opponent
    replaced) in `world`: what `train_library(reuse=library)` takes instead of training."""
    if library.world != world:
        return []
    return [name for name in opponents if name in library.pairs
            and library.pairs[name].config == replace(config, opponent=name)]


def reuse_from(libraries: Sequence[Library], world: WorldConfig = DEFAULT_CONFIG) -> Library:
    """One library of the pairs of `libraries` trained in `world`, for `train_library(reuse=...)`:
    where several hold a pair for one opponent, the first one's."""
    pairs: dict[str, TrainedPair] = {}
    for library in libraries:
        if library.world == world:
            pairs.update({n: p for n, p in library.pairs.items() if n not in pairs})
    return Library(pairs, world)


def train_library(
    config: TrainConfig,
    *,
    opponents: Sequence[str] = OPPONENT_NAMES,
    world: WorldConfig = DEFAULT_CONFIG,
    checkpoint_dir: str | os.PathLike[str] | None = None,
    workers: int = 1,
    progress: bool = True,
    observers: Sequence[Observer] = (),
    plugins: Sequence[str] = (),
    reuse: Library | None = None,
    ray: str | None = None,
) -> Library:
    """Train one pair per opponent: `config` with its `opponent` replaced by each name.

    The pairs are independent given (config.seed, opponent), so the result does not depend on
    `workers` (processes training pairs side by side; each uses config.torch_threads threads),
    nor on which other opponents are trained beside them.

    Args:
        config: hyper-parameters shared by every pair (its `opponent` field is ignored).
        opponents: the opponent policies to answer, in library order.
        world: the world's constants.
        checkpoint_dir: folder for one resumable checkpoint per pair (<opponent>.pt).
        workers: number of processes.
        progress: show progress bars.
        observers: receive every pair's training data (only with workers=1: they live in this
            process).
        plugins: modules that register the opponents of your own (`sim.plugins`), loaded in
            every worker process.
        reuse: a library whose pairs trained with exactly this run's config (seed, steps and
            every hyper-parameter) and world are taken as they are instead of trained again:
            training is deterministic, so they are the pairs this run would train.
        ray: train the pairs as Ray tasks (`learning.infra.cluster.ray_tasks`) on the cluster at
            this address, or on a local Ray instance of `workers` CPUs if "": the same weights.
            Checkpoints are written by whichever node trains a pair, so a resume across nodes
            needs `checkpoint_dir` on a filesystem they share.

    Returns:
        The library (not yet saved: call `.save(path)`).
    """
    load_plugins(plugins)
    check_opponents(opponents, world)
    configs = [replace(config, opponent=name) for name in opponents]
    folder = None if checkpoint_dir is None else Path(checkpoint_dir)
    checkpoints = [None if folder is None else str(folder / f"{c.opponent}.pt") for c in configs]
    if observers and (workers > 1 or ray is not None):
        raise ValueError("training observers (recording) need workers=1 and no Ray")
    pairs = {} if reuse is None else {name: reuse.pairs[name] for name in
                                      reusable(reuse, config, opponents, world)}
    todo = [(c, p) for c, p in zip(configs, checkpoints, strict=True) if c.opponent not in pairs]
    check_checkpoints([c for c, _ in todo], [p for _, p in todo], world)
    if ray is not None:
        results: list[Any] = [None] * len(todo)
        tasks = [(c, p, tuple(plugins)) for c, p in todo]
        for i, result in tqdm(ray_tasks(_train_task, world, tasks, address=ray, cpus=workers),
                              total=len(todo), desc="pairs", disable=not progress):
            results[i] = result
    elif workers <= 1:
        for c, p in todo:
            pairs[c.opponent] = train(c, world=world, checkpoint=p, progress=progress,
                                      observers=observers)
    else:
        with worker_pool(workers) as pool:
            futures = [pool.submit(_train_worker, c, world, p, progress, i % workers,
                                   tuple(plugins))
                       for i, (c, p) in enumerate(todo)]
            results = [f.result() for f in futures]
    if ray is not None or workers > 1:
        for (c, _), (policy_state, model_state, training) in zip(todo, results, strict=True):
            policy, model = build_models(c.model, world)
            policy.load_state_dict(policy_state)
            model.load_state_dict(model_state)
            pairs[c.opponent] = TrainedPair(c.opponent, policy.eval(), model.eval(), c, training)
    return Library({c.opponent: pairs[c.opponent] for c in configs}, world)


__all__ = ["WARM_STARTS", "BatchRecord", "Observer", "StepRecord", "Trainer", "WarmStart",
           "check_checkpoints", "derive_seed", "reusable", "train", "train_library", "world_seeds"]
