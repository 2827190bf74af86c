"""Screen other ways to begin a new pair from an old one, against a new opponent.

How the screen of warm starts against `chaser` was made ("How far a warm start could
go"): each variant trains as `bayeslab extend` trains (the library pairs' hyper-parameters, the
new opponent's seeds), begins from the old pair as it says, and prints its steps to a mean
reward of 9 and the mean reward of its last 20 batches of 64 episodes.

    cold      the seeded initialisation (`extend --cold`)
    copy      the old pair's weights, policy and opponent model (`extend --warm-start copy`)
    sp50      shrink and perturb (Ash & Adams 2020, "On Warm-Starting Neural Network
              Training"): every actor-critic weight halfway between the old pair's and the
              seeded initialisation's, theta_0 = 0.5 theta_old + 0.5 theta_init (spNN: NN/100);
              the opponent model the old pair's
    critic    a fresh actor; the old pair's critic and opponent model
    model     a fresh actor-critic; the old pair's opponent model
    head      the old pair's weights, but the actor's output layer the seeded initialisation's
              (a near-uniform first policy on the old hidden features: the last-layer reset of
              Nikishin et al. 2022, "The Primacy Bias in Deep Reinforcement Learning")
    advice    a fresh actor-critic that also reads what every library policy would do: their
              action probabilities, each given its own opponent model's mean z on the same
              episode, as extra inputs (frozen old columns feeding a new one, as Progressive
              Networks, Rusu et al. 2016); a fresh opponent model
    a2t       A2T (Rajendran et al. 2017, "Attend, Adapt and Transfer"): the policy is a
              mixture, w_0(s) pi_base(a | s) + sum_i w_i(s) pi_i(a | s), of a fresh base
              network and every library policy pi_i (given its own opponent model's mean z),
              with the weights w(s) a softmax of a fresh attention network, all learned by the
              A2C loss on the mixture; base, attention and critic read o, z and the advice
    a2t90     as a2t, but w begins at 0.9 on the old pair's policy (the attention's bias)
    own       a ceiling, not a method: the cold start's own pair once its 10-batch mean
              reward first reaches --own-level (default 7.05, clockwise's score against
              chaser on 256 episodes, above any pair's on 4096) as a "copy" start of a new
              run, fresh optimisers and schedule: a start at the old pair's level with the
              networks of the cold start itself; its steps to 9 are counted from there

Usage (training seed 1, 1,408,000 steps of the 8M-step schedule):
    .venv/bin/python research/warm_start_screen.py sp50 --seed 1 --batches 220
"""

from __future__ import annotations

import argparse
import copy
import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from learning.extend import run_record
from learning.infra.files import atomic_write
from learning.infra.processes import torch_threads
from learning.library import DEFAULT_LIBRARY, load_library
from learning.networks import _layer, build_models
from learning.train import Trainer, WarmStart, _Rollout, steps_to_reach
from sim.actions import N_ACTIONS
from sim.plugins import load_plugins
from viz import figures


class Advised(Trainer):
    """The "advice" variant: the policy's z is followed by every library policy's action
    probabilities (`_policy_z`, read by its own `_collect`), each adviser's GRU carried
    through the episode."""

    def __init__(self, config, library) -> None:
        super().__init__(config, world=library.world)
        self.advisers = [(copy.deepcopy(p.policy).eval().requires_grad_(False),
                          copy.deepcopy(p.model).eval().requires_grad_(False))
                         for p in library.pairs.values()]
        wide = replace(config.model, latent_dim=config.model.latent_dim
                       + N_ACTIONS * len(self.advisers))
        self.policy = build_models(wide, library.world, seed=config.seed)[0]
        self.policy_opt = torch.optim.Adam(self.policy.parameters(), lr=config.policy_lr,
                                           eps=config.adam_eps)
        self._states = None

    def _run_batch(self):
        self._states = [model.initial_state(self.config.num_envs) for _, model in self.advisers]
        return super()._run_batch()

    @torch.no_grad()
    def _collect(self, obs, state, prev, t0):
        """`Trainer._collect` with the advice after z (no observers)."""
        steps = {k: [] for k in ("obs", "prev", "z", "act", "rew", "pobs", "pact")}
        start_state = state
        for _ in range(self.config.rollout_steps):
            o = torch.from_numpy(obs)
            steps["pobs"].append(torch.from_numpy(self.envs.predator_observations()))
            mean, logvar, state = self.model.encode_step(o, prev, state)
            z = self._policy_z(self.model.sample(mean, logvar, self.act_gen), o, prev)
            logits, _ = self.policy(o, z)
            actions = torch.multinomial(F.softmax(logits, -1), 1, generator=self.act_gen)[:, 0]
            next_obs, rewards, _, _, infos = self.envs.step(actions.numpy())
            for key, value in (("obs", o), ("prev", prev), ("z", z), ("act", actions),
                               ("rew", torch.from_numpy(rewards.astype(np.float32))),
                               ("pact", torch.from_numpy(
                                   infos["predator_actions"].astype(np.int64)))):
                steps[key].append(value)
            obs, prev = next_obs, actions
        o = torch.from_numpy(obs)
        mean, logvar, _ = self.model.encode_step(o, prev, state)
        _, next_value = self.policy(o, self._policy_z(self.model.sample(mean, logvar,
                                                                          self.act_gen),
                                                      o, prev, last=True))
        rollout = _Rollout(*(torch.stack(steps[k]) for k in
                             ("obs", "prev", "z", "act", "rew", "pobs", "pact")),
                           start_state, next_value)
        return rollout, obs, state, prev

    def _policy_z(self, z, obs, prev, *, last=False):
        probs, states = [], []
        for (policy, model), state in zip(self.advisers, self._states, strict=True):
            mean, _, state = model.encode_step(obs, prev, state)
            probs.append(F.softmax(policy(obs, mean)[0], -1))
            states.append(state)
        if not last:
            self._states = states
        return torch.cat([z, *probs], -1)


class Mixture(nn.Module):
    """A2T's policy over an `ActorCritic` that reads o, z and the advice (as "advice"): the
    log of w_0 softmax(base logits) + sum_i w_i pi_i, w a softmax of an attention MLP's
    output (its last layer at CleanRL's 0.01 gain, so w begins near uniform)."""

    def __init__(self, inner: nn.Module, latent_dim: int, n_advisers: int, hidden: int,
                 seed: int) -> None:
        super().__init__()
        self.inner, self.latent_dim, self.n_advisers = inner, latent_dim, n_advisers
        n_in = inner.actor[0].in_features
        with torch.random.fork_rng(devices=[]), torch_threads(1):  # as build_models
            torch.manual_seed(seed)
            self.attention = nn.Sequential(_layer(n_in, hidden), nn.Tanh(),
                                           _layer(hidden, hidden), nn.Tanh(),
                                           _layer(hidden, n_advisers + 1, std=0.01))

    def forward(self, obs, z):
        x = self.inner._inputs(obs, z)  # once, for the base, its critic and the attention
        logits, values = self.inner.actor(x), self.inner.critic(x).squeeze(-1)
        w = F.softmax(self.attention(x), -1)
        advice = z[..., self.latent_dim:].detach().unflatten(-1, (self.n_advisers, N_ACTIONS))
        p = w[..., :1] * F.softmax(logits, -1) + (w[..., 1:, None] * advice).sum(-2)
        return torch.log(p.clamp_min(1e-12)), values


def trainer(variant: str, config, library, start: str, own_level: float = 7.05) -> Trainer:
    """A trainer that begins as `variant` says: "cold" and "copy" as `extend` begins them
    (`learning.train.WarmStart`), the others set here (the optimisers hold the same tensors)."""
    old = library[start]
    if variant == "copy":
        return Trainer(config, world=library.world, start=old, warm=WarmStart("copy"))
    if variant == "advice":
        return Advised(config, library)
    if variant == "own":
        cold = Trainer(config, world=library.world, progress=False)
        while steps_to_reach(cold.history, own_level) is None:
            cold.run(max_batches=1)
        returns = [h.mean_return for h in cold.history]
        print(f"the cold start after {cold.history[-1].timesteps} steps: mean reward of its "
              f"last 10 batches {np.mean(returns[-10:]):.2f}")
        return Trainer(config, world=library.world, start=cold.pair(), warm=WarmStart("copy"))
    if variant.startswith("a2t"):
        new = Advised(config, library)
        new.policy = Mixture(new.policy, config.model.latent_dim, len(new.advisers),
                             config.model.policy_hidden, seed=config.seed)
        if variant == "a2t90":  # w_start = 0.9: its bias log(9 n) over the others' 0
            with torch.no_grad():
                n = len(new.advisers)
                new.policy.attention[-1].bias[1 + list(library.pairs).index(start)] = (
                    math.log(9 * n))
        new.policy_opt = torch.optim.Adam(new.policy.parameters(), lr=config.policy_lr,
                                          eps=config.adam_eps)
        return new
    new = Trainer(config, world=library.world)
    if variant == "cold":
        return new
    fresh, weights = new.policy.state_dict(), old.policy.state_dict()
    if variant.startswith("sp"):
        a = float(variant[2:]) / 100
        policy = {k: a * weights[k] + (1 - a) * fresh[k] for k in weights}
    elif variant == "critic":
        policy = {k: weights[k] if k.startswith("critic") else fresh[k] for k in fresh}
    elif variant == "model":
        policy = fresh
    elif variant == "head":
        policy = {k: fresh[k] if k.startswith("actor.4.") else weights[k] for k in fresh}
    else:
        raise SystemExit(f"unknown variant {variant!r}")
    new.policy.load_state_dict(policy)
    new.model.load_state_dict(old.model.state_dict())
    return new


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("variant")
    parser.add_argument("--opponent", default="chaser")
    parser.add_argument("--start", default="clockwise", help="the old pair to begin from")
    parser.add_argument("--seed", type=int, default=1, help="training seed")
    parser.add_argument("--batches", type=int, default=220)
    parser.add_argument("--library", default=str(DEFAULT_LIBRARY))
    parser.add_argument("--own-level", type=float, default=7.05,
                        help="own: the cold start's 10-batch mean reward at which it restarts")
    parser.add_argument("--curve", help="write each batch's mean reward here (JSON, as a run of "
                        "extend.json) and its plot beside it (PNG)")
    args = parser.parse_args()
    examples = Path(__file__).resolve().parents[1] / "examples"
    load_plugins([str(examples / "chaser.py"), str(examples / "ambush.py")])
    library = load_library(args.library)
    base = next(iter(library.pairs.values())).config
    config = replace(base, opponent=args.opponent, seed=args.seed)
    run = trainer(args.variant, config, library, args.start, args.own_level).run(
        max_batches=args.batches)
    returns = [h.mean_return for h in run.history]
    summary = run.summary(points=len(run.history))  # the curve batch by batch
    steps = summary["steps_to_9"]
    if args.curve:  # as a run of extend.json, and its plot beside it
        report = {"opponent": args.opponent, "warm_start": args.start,
                  "warm_start_method": {"method": args.variant},
                  "runs": {"cold" if args.variant == "cold" else "warm": run_record(summary)}}
        atomic_write(args.curve, json.dumps(report))
        figures.learning_curves(report, Path(args.curve).with_suffix(".png"))
        print(f"wrote {args.curve} and {Path(args.curve).with_suffix('.png')}")
    print(f"{args.variant} vs {args.opponent} from {args.start}, training seed {args.seed}: "
          f"steps to 9 {steps}, mean reward of the last 20 "
          f"batches {np.mean(returns[-20:]):.2f} after {run.history[-1].timesteps} steps")


if __name__ == "__main__":
    main()
