"""Warm starts of a training run from an old pair (`learning.train.WarmStart`): the weight copy
and Kickstarting (Schmitt et al. 2018), on tiny networks (each test well under a few seconds)."""

import math
from dataclasses import replace

import pytest
import torch
from torch.nn import functional as F

from learning.config import TrainConfig
from learning.library import TrainedPair
from learning.networks import ModelConfig, build_models
from learning.train import WARM_STARTS, Trainer, WarmStart, derive_seed
from sim.opponents import seed_key

TINY_MODEL = ModelConfig(policy_hidden=16, embed_dim=16, encoder_hidden=16, latent_dim=4,
                         decoder_hidden=16)
TINY = TrainConfig(opponent="vertical", seed=3, num_envs=4, total_timesteps=4 * 100 * 2,
                   rollout_steps=10, mmd_samples=64, model=TINY_MODEL)
"""Two batches of four 100-step episodes, ten updates each, with tiny networks."""
FAVOURITE = 0
"""The teacher's action: it plays it with probability e^6 / (e^6 + 4) = 0.990 everywhere."""


def _teacher() -> TrainedPair:
    """A sure old pair (trained against `horizontal`): its policy picks FAVOURITE whatever it
    sees; its opponent model is a seeded initialisation."""
    policy, model = build_models(TINY_MODEL, seed=11)
    with torch.no_grad():
        head = policy.actor[-1]
        head.weight.zero_()
        head.bias.zero_()
        head.bias[FAVOURITE] = 6.0
    return TrainedPair("horizontal", policy, model, replace(TINY, opponent="horizontal"))


def _states_equal(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def _probs(trainer: Trainer, n: int = 256) -> torch.Tensor:
    """(n, 5) the trainer's policy on seeded observations and latents."""
    g = torch.Generator().manual_seed(5)
    obs = (torch.rand(n, 14, generator=g) - 0.5) * 10.0
    z = torch.randn(n, TINY_MODEL.latent_dim, generator=g)
    with torch.no_grad():
        return F.softmax(trainer.policy(obs, z)[0], -1)


def _entropy(probs: torch.Tensor) -> float:
    return float(-(probs * probs.log()).sum(-1).mean())


def test_the_distillation_weight_decays_linearly_to_zero_by_hand():
    kick = WarmStart("kickstart", kickstart_lambda=2.0, kickstart_steps=1000)
    assert [kick.weight(t) for t in (0, 250, 500, 1000, 5000)] == [2.0, 1.5, 1.0, 0.0, 0.0]
    assert WarmStart("copy", kickstart_lambda=2.0).weight(0) == 0.0
    assert WarmStart().method == "copy" and WARM_STARTS == ("copy", "kickstart")


@pytest.mark.parametrize("kwargs, message", [
    ({"method": "soften"}, "unknown warm start 'soften'"),
    ({"method": "kickstart", "kickstart_lambda": -1.0}, "kickstart_lambda"),
    ({"method": "kickstart", "kickstart_lambda": math.nan}, "kickstart_lambda"),
    ({"method": "kickstart", "kickstart_steps": 0}, "kickstart_steps"),
])
def test_a_bad_warm_start_is_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        WarmStart(**kwargs)


def test_a_kickstart_begins_with_the_teachers_opponent_model_and_a_fresh_unsure_policy():
    teacher = _teacher()
    kick = Trainer(TINY, progress=False, start=teacher, warm=WarmStart("kickstart"))
    cold = Trainer(TINY, progress=False)
    copy = Trainer(TINY, progress=False, start=teacher)
    # The student's policy is the cold start's seeded initialisation, bit for bit ...
    assert _states_equal(kick.policy.state_dict(), cold.policy.state_dict())
    fresh, _ = build_models(TINY_MODEL, seed=derive_seed(TINY.seed, seed_key("vertical"), 0))
    assert _states_equal(kick.policy.state_dict(), fresh.state_dict())
    # ... its opponent model the teacher's, and the teacher is kept frozen beside it.
    assert _states_equal(kick.model.state_dict(), teacher.model.state_dict())
    assert _states_equal(kick.teacher[0].state_dict(), teacher.policy.state_dict())
    assert not any(p.requires_grad for net in kick.teacher for p in net.parameters())
    # The copy is as sure as the teacher (entropy 0.080 nats: 0.990 on one action); the
    # kickstarted student starts near uniform, within 0.01 nats of ln 5 (its last layer has
    # orthogonal weights of gain 0.01).
    sure = math.log(math.exp(6) + 4) - 6 * math.exp(6) / (math.exp(6) + 4)
    assert _entropy(_probs(copy)) == pytest.approx(sure, abs=1e-5) and sure < 0.09
    assert _entropy(_probs(kick)) > math.log(5) - 0.01
    assert copy.teacher is None and cold.teacher is None and cold.warm is None


def test_kickstarting_pulls_the_student_toward_the_teacher_and_is_seeded():
    teacher = _teacher()
    config = replace(TINY, policy_lr=1e-2, anneal_lr=False)
    kick = WarmStart("kickstart", kickstart_lambda=5.0, kickstart_steps=10**9)
    runs = [Trainer(config, progress=False, start=teacher, warm=kick).run() for _ in range(2)]
    alone = Trainer(config, progress=False, start=teacher,
                    warm=WarmStart("kickstart", kickstart_lambda=0.0)).run()
    start = _probs(Trainer(config, progress=False))[:, FAVOURITE].mean()
    taught = _probs(runs[0])[:, FAVOURITE].mean()
    untaught = _probs(alone)[:, FAVOURITE].mean()
    # 20 Adam steps of 0.01 on the distillation term move the favourite's probability from
    # about 1/5 well up; without it (lambda 0) A2C alone leaves it near 1/5.
    assert abs(start - 0.2) < 0.01 and abs(untaught - 0.2) < 0.1
    assert taught > 0.5 and taught > untaught + 0.25
    # Same seed, same weights; the teacher never moved.
    for a, b in ((runs[0].policy, runs[1].policy), (runs[0].model, runs[1].model),
                 (runs[0].teacher[0], teacher.policy), (runs[0].teacher[1], teacher.model)):
        assert _states_equal(a.state_dict(), b.state_dict())


def test_a_kickstart_resumes_bit_identically_and_only_as_a_kickstart(tmp_path):
    teacher = _teacher()
    three = replace(TINY, total_timesteps=4 * 100 * 3)
    kick = WarmStart("kickstart", kickstart_lambda=1.0, kickstart_steps=800)
    whole = Trainer(three, progress=False, start=teacher, warm=kick).run()
    checkpoint = tmp_path / "run.pt"
    Trainer(three, progress=False, start=teacher, warm=kick,
            checkpoint=checkpoint).run(max_batches=1)
    resumed = Trainer(three, progress=False, start=teacher, warm=kick, checkpoint=checkpoint)
    assert resumed.batch == 1
    resumed.run()
    for a, b in ((whole.policy, resumed.policy), (whole.model, resumed.model)):
        assert _states_equal(a.state_dict(), b.state_dict())
    assert whole.summary()["warm_start_method"] == kick.to_dict()
    for other in ({"start": teacher}, {}, {"start": teacher, "warm": replace(kick,
                                                                              kickstart_steps=9)}):
        with pytest.raises(ValueError, match="another warm start"):
            Trainer(three, progress=False, checkpoint=checkpoint, **other)


def test_extend_refuses_a_bad_warm_start_in_one_line(tmp_path, capsys):
    import bayeslab

    assert bayeslab.arguments.WARM_START_CHOICES == WARM_STARTS
    out = tmp_path / "lib2"
    for flags, message in ((["--warm-start", "soften"], "invalid choice: 'soften'"),
                           (["--kickstart-lambda", "-1"], "must be a finite number >= 0"),
                           (["--kickstart-steps", "0"], "must be at least 1"),
                           (["--warm-episodes", "1"], "must be at least 2")):
        with pytest.raises(SystemExit) as exit_:
            bayeslab.main(["extend", "--opponent", "vertical", "--out", str(out), *flags])
        assert exit_.value.code == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and message in err[0], err
    assert not any(tmp_path.iterdir())


@pytest.mark.usefixtures("forget_plugins")
def test_extend_kickstarts_with_its_own_training_seed(untrained_library):
    from pathlib import Path

    from learning.extend import ExtendConfig, extend_library
    from learning.library import Library
    from sim.plugins import load_plugins

    ambush = str(Path(__file__).resolve().parents[1] / "examples" / "ambush.py")
    lib, _ = untrained_library
    load_plugins([ambush])
    small = Library({n: replace(p, config=replace(p.config, num_envs=4, rollout_steps=50))
                     for n, p in lib.pairs.items()}, lib.world, lib.extras)
    config = ExtendConfig("ambush", total_timesteps=400, warm_episodes=4, seed=1, cold=True,
                          warm=WarmStart("kickstart", kickstart_lambda=0.5, kickstart_steps=200),
                          train_seed=5)
    bigger, report = extend_library(small, config, plugins=[ambush])
    method = {"method": "kickstart", "kickstart_lambda": 0.5, "kickstart_steps": 200}
    assert report["warm_start_method"] == method and report["train_seed"] == 5
    pair = bigger["ambush"]
    assert pair.config.seed == 5 and pair.training["warm_start_method"] == method
    assert pair.training["warm_start"] == report["warm_start"]
    assert set(report["runs"]) == {"warm", "cold"}
    with pytest.raises(ValueError, match="unknown warm start 'soften'"):
        replace(config, warm=WarmStart("soften"))
