"""Screen other ways to begin a new pair from an old one, against a new opponent.

How the README's screen of warm starts against `chaser` was made ("How far a warm start could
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

Usage (the README's runs: training seed 1, 1,408,000 steps of the 8M-step schedule):
    .venv/bin/python examples/warm_start_screen.py sp50 --seed 1 --batches 220
"""

from __future__ import annotations

import argparse
import copy
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from torch.nn import functional as F

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout

from learning.library import DEFAULT_LIBRARY, load_library
from learning.models import build_models
from learning.train import Trainer, WarmStart, _Rollout, steps_to_reach
from sim.actions import N_ACTIONS
from sim.plugins import load_plugins


class Advised(Trainer):
    """The "advice" variant: the policy's z is followed by every library policy's action
    probabilities (`_collect` is `Trainer._collect` with them appended)."""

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

    def _advice(self, o, prev, *, keep: bool = True) -> torch.Tensor:
        probs, states = [], []
        for (policy, model), state in zip(self.advisers, self._states, strict=True):
            mean, _, state = model.encode_step(o, prev, state)
            probs.append(F.softmax(policy(o, mean)[0], -1))
            states.append(state)
        if keep:
            self._states = states
        return torch.cat(probs, -1)

    @torch.no_grad()
    def _collect(self, obs, state, prev, t0):
        T, N = self.config.rollout_steps, self.config.num_envs
        if t0 == 0:  # a new batch of episodes
            self._states = [model.initial_state(N) for _, model in self.advisers]
        bufs = {k: [] for k in ("obs", "prev", "z", "act", "rew", "pobs", "pact")}
        start_state = state
        for _ in range(T):
            o = torch.from_numpy(obs)
            bufs["pobs"].append(torch.from_numpy(self.envs.predator_observations()))
            mean, logvar, state = self.model.encode_step(o, prev, state)
            z = torch.cat([self.model.sample(mean, logvar, self.act_gen),
                           self._advice(o, prev)], -1)
            logits, _ = self.policy(o, z)
            actions = torch.multinomial(F.softmax(logits, -1), 1, generator=self.act_gen)[:, 0]
            next_obs, rewards, _, _, infos = self.envs.step(actions.numpy())
            for k, v in (("obs", o), ("prev", prev), ("z", z), ("act", actions),
                         ("rew", torch.from_numpy(rewards.astype(np.float32))),
                         ("pact", torch.from_numpy(infos["predator_actions"].astype(np.int64)))):
                bufs[k].append(v)
            obs, prev = next_obs, actions
        o = torch.from_numpy(obs)
        mean, logvar, _ = self.model.encode_step(o, prev, state)
        z = torch.cat([self.model.sample(mean, logvar, self.act_gen),
                       self._advice(o, prev, keep=False)], -1)
        _, next_value = self.policy(o, z)
        rollout = _Rollout(*(torch.stack(bufs[k]) for k in ("obs", "prev", "z", "act", "rew",
                                                             "pobs", "pact")),
                           start_state, next_value)
        return rollout, obs, state, prev


def trainer(variant: str, config, library, start: str) -> Trainer:
    """A trainer that begins as `variant` says: "cold" and "copy" as `extend` begins them
    (`learning.train.WarmStart`), the others set here (the optimisers hold the same tensors)."""
    old = library[start]
    if variant == "copy":
        return Trainer(config, world=library.world, start=old, warm=WarmStart("copy"))
    if variant == "advice":
        return Advised(config, library)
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
    args = parser.parse_args()
    here = Path(__file__).resolve().parent
    load_plugins([str(here / "chaser.py"), str(here / "ambush.py")])
    library = load_library(args.library)
    base = next(iter(library.pairs.values())).config
    config = replace(base, opponent=args.opponent, seed=args.seed)
    run = trainer(args.variant, config, library, args.start).run(max_batches=args.batches)
    returns = [h.mean_return for h in run.history]
    print(f"{args.variant} vs {args.opponent} from {args.start}, training seed {args.seed}: "
          f"steps to 9 {steps_to_reach(run.history, 9.0)}, mean reward of the last 20 "
          f"batches {np.mean(returns[-20:]):.2f} after {run.history[-1].timesteps} steps")


if __name__ == "__main__":
    main()
