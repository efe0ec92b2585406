"""Losses over an ActorValueOperator's halves run the shared trunk once per step: same losses and
gradients as running it for the actor and again for the critic."""

import pytest
import torch
from omegaconf import OmegaConf
from tensordict import TensorDict
from torchrl.data import Categorical, Unbounded

from pg_modules.app.builders.modules import build_actor_critic
from pg_modules.objectives import A2CLoss, ClipPPOLoss, total_loss


def _model(seed=0):
    torch.manual_seed(seed)
    net = OmegaConf.create({"name": "mlp", "hidden": [16, 16], "activation": "tanh", "shared_trunk": True})
    return build_actor_critic(net, OmegaConf.create({"name": "categorical"}), Unbounded((5,)), Categorical(3))


def _batch(seed=0):
    generator = torch.Generator().manual_seed(seed)
    done = torch.rand(4, 6, 1, generator=generator) < 0.2
    return TensorDict(
        {
            "observation": torch.randn(4, 6, 5, generator=generator),
            "action": torch.randint(3, (4, 6), generator=generator),
            "action_log_prob": -torch.rand(4, 6, generator=generator),
            "hidden": torch.full((4, 6, 16), 7.0),  # stale trunk output from the collector: never used
            "next": {
                "observation": torch.randn(4, 6, 5, generator=generator),
                "reward": torch.randn(4, 6, 1, generator=generator),
                "done": done,
                "terminated": done,
            },
        },
        [4, 6],
    )


@pytest.mark.parametrize("loss_class", [A2CLoss, ClipPPOLoss])
@pytest.mark.parametrize("separate_losses", [False, True])
@pytest.mark.parametrize("functional", [True, False])
def test_shared_trunk_runs_once_with_the_same_losses_and_gradients(loss_class, separate_losses, functional, monkeypatch):
    def run(one_pass):
        actor, critic = _model()
        loss = loss_class(actor, critic, separate_losses=separate_losses, functional=functional, entropy_coeff=0.01)
        assert loss._shared_trunk() is not None
        if not one_pass:
            monkeypatch.setattr(loss, "_shared_trunk", lambda: None)
        calls = []
        actor.module[0].module.register_forward_hook(lambda *args: calls.append(1))
        data = _batch()
        loss.value_estimator(data)  # the advantage first, as the trainer does for PPO
        calls.clear()
        out = loss(data)
        total_loss(out).backward()
        grads = {name: p.grad.clone() for name, p in loss.named_parameters() if p.grad is not None}
        return out.detach(), grads, len(calls), loss

    fast, fast_grads, fast_calls, fast_loss = run(True)
    slow, slow_grads, slow_calls, _ = run(False)
    assert (fast_calls, slow_calls) == (1, 2)
    assert not any("trunk_output" in name for name in fast_loss.__dict__), "the trunk output is passed, never kept"
    for key in slow.keys():
        torch.testing.assert_close(fast[key], slow[key], msg=key)
    assert fast_grads.keys() == slow_grads.keys()
    for name in slow_grads:
        torch.testing.assert_close(fast_grads[name], slow_grads[name], msg=name)


def test_separate_losses_keeps_the_critic_out_of_the_trunk_on_the_one_pass():
    actor, critic = _model()
    loss = A2CLoss(actor, critic, separate_losses=True, entropy_coeff=0.0)
    data = _batch()
    out = loss(data)
    out["loss_critic"].backward()
    trunk = actor.module[0].module
    assert all(p.grad is None or not p.grad.any() for p in trunk.parameters())
    assert any(p.grad is not None and p.grad.any() for p in critic.module[1].parameters())


@pytest.mark.parametrize("loss_class", [A2CLoss, ClipPPOLoss])
def test_the_critic_takes_the_trunk_output_as_an_argument(loss_class):
    actor, critic = _model()
    loss = loss_class(actor, critic)
    data = _batch()
    loss.value_estimator(data)
    _, _, trunk_output = loss._log_prob_and_trunk(data.copy(), isolate=True)
    assert trunk_output is not None
    with_trunk, without = loss.loss_critic(data.copy(), trunk_output), loss.loss_critic(data.copy())
    torch.testing.assert_close(with_trunk[0], without[0])
