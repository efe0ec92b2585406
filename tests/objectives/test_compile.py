"""``torch.compile(fullgraph=True)`` of every loss (advantage precomputed) and every estimator.

A graph break fails the compile; the compiled call must give the eager numbers. Slow (a few
seconds of compilation each): ``pytest -m slow``, as CI runs it.
"""

from __future__ import annotations

import pytest
import torch
import torch._dynamo

from pg_modules.advantages import GAE, TD0, TD1, MonteCarloReturn, NStep, TDLambda
from pg_modules.modules import deterministic_actor
from pg_modules.objectives import A2CLoss, ClipPPOLoss, DDPGLoss, PPOLoss, QActorCriticLoss, ReinforceLoss
from tests.objectives.models import (
    ACT_DIM,
    OBS,
    action_value,
    continuous_actor,
    discrete_actor,
    mlp,
    state_action_value,
    state_value,
    transitions,
)

pytestmark = pytest.mark.slow

torch.manual_seed(0)


def _batch(continuous: bool):
    batch = transitions()
    g = torch.Generator().manual_seed(1)
    shape = batch.shape
    batch["action"] = torch.rand(*shape, ACT_DIM, generator=g) * 1.8 - 0.9 if continuous else torch.randint(3, shape, generator=g)
    batch["action_log_prob"] = -torch.rand(shape, generator=g)
    batch["advantage"] = torch.randn(*shape, 1, generator=g)
    batch["value_target"] = torch.randn(*shape, 1, generator=g)
    batch["state_value"] = torch.randn(*shape, 1, generator=g)
    return batch


def _assert_compiles_to_the_eager_numbers(module, batch):
    torch._dynamo.reset()
    torch.manual_seed(0)
    eager = module(batch.clone())
    torch.manual_seed(0)
    compiled = torch.compile(module, fullgraph=True)(batch.clone())
    for key, value in eager.items(True, True):
        torch.testing.assert_close(compiled[key], value, rtol=1e-4, atol=1e-5, msg=lambda m, key=key: f"{key}: {m}")


LOSSES = {
    "A2C discrete": lambda: A2CLoss(discrete_actor(), state_value()),
    "A2C continuous": lambda: A2CLoss(continuous_actor(), state_value()),
    "ClipPPO clipped value": lambda: ClipPPOLoss(discrete_actor(), state_value(), clip_value=0.2, normalize_advantage=True),
    "ClipPPO continuous": lambda: ClipPPOLoss(continuous_actor(), state_value(), delay_actor=True),
    "PPO": lambda: PPOLoss(discrete_actor(), state_value()),
    "Reinforce with entropy": lambda: ReinforceLoss(discrete_actor(), state_value(), entropy_coeff=0.01),
    "QAC": lambda: QActorCriticLoss(discrete_actor(), action_value()),
}


@pytest.mark.filterwarnings("ignore:No target network updater")
@pytest.mark.parametrize("name", LOSSES)
def test_every_loss_compiles_whole(name):
    loss = LOSSES[name]()
    batch = _batch(continuous="continuous" in name)
    if name == "QAC":
        batch = batch.exclude("advantage")  # QAC reads its target from value_target
    # continuous actors sample their entropy: the seed makes both runs draw alike
    _assert_compiles_to_the_eager_numbers(loss, batch)


@pytest.mark.filterwarnings("ignore:No target network updater")
def test_ddpg_compiles_whole():
    from torchrl.data import Bounded

    actor = deterministic_actor(mlp(OBS, ACT_DIM), Bounded(-1.0, 1.0, (ACT_DIM,)))
    loss = DDPGLoss(actor, state_action_value())
    loss.make_value_estimator(gamma=0.99)
    batch = _batch(continuous=True).exclude("advantage", "value_target", "state_value", "action_log_prob")
    _assert_compiles_to_the_eager_numbers(loss, batch)


ESTIMATORS = {
    "GAE": lambda v: GAE(gamma=0.9, lmbda=0.95, value_network=v),
    "TD0": lambda v: TD0(gamma=0.9, value_network=v),
    "TD1": lambda v: TD1(gamma=0.9, value_network=v),
    "TDLambda": lambda v: TDLambda(gamma=0.9, lmbda=0.9, value_network=v),
    "NStep": lambda v: NStep(gamma=0.9, n=3, value_network=v),
    "MonteCarloReturn": lambda v: MonteCarloReturn(gamma=0.9, baseline="value", value_network=v),
}


@pytest.mark.parametrize("name", ESTIMATORS)
def test_every_estimator_compiles_whole(name):
    estimator = ESTIMATORS[name](state_value())
    batch = _batch(continuous=False).exclude("advantage", "value_target", "state_value")
    _assert_compiles_to_the_eager_numbers(estimator, batch)
