"""DPGLoss / DDPGLoss: TorchRL's DDPGLoss drop-in (signature, keys, outputs, numbers, gradients) and the contract."""

import dataclasses
import inspect
from copy import deepcopy

import pytest
import torch
from tensordict import TensorDict
from torch import nn
from torchrl.data import Bounded
from torchrl.objectives import DDPGLoss as TorchRLDDPGLoss
from torchrl.objectives import HardUpdate, SoftUpdate
from torchrl.objectives.utils import ValueEstimators
from torchrl.objectives.value import TD0Estimator

from pg_modules.advantages import TD0
from pg_modules.modules import deterministic_actor, state_action_value_critic
from pg_modules.objectives import LOSS_NAMES, DDPGLoss, DPGLoss, total_loss
from pg_modules.objectives import SoftUpdate as FusedSoftUpdate
from tests.objectives.contract import LossContract, assert_same, run
from tests.objectives.models import ACT_DIM, OBS, mlp, transitions

pytestmark = pytest.mark.filterwarnings("ignore:No target network updater")
SPEC = Bounded(-1.0, 1.0, (ACT_DIM,))


def actor(in_key="observation", n_in=OBS):
    return deterministic_actor(mlp(n_in, ACT_DIM), SPEC, in_key)


def critic(in_key="observation", n_in=OBS):
    return state_action_value_critic(mlp(n_in + ACT_DIM, 1), (in_key, "action"))


def replay_batch(shape=(3, 12), seed=0) -> TensorDict:
    """Transitions with uniform actions in the bounds (terminations and truncations included)."""
    td = transitions(shape, seed)
    td.set("action", torch.rand(*shape, ACT_DIM, generator=torch.Generator().manual_seed(seed)) * 2 - 1)
    return td


class TestDPGContract(LossContract):
    loss_class = DPGLoss
    renamed_fields = ("reward",)  # the critic reads "action" itself
    precomputed_keys = ()  # as TorchRL's DDPGLoss, the target is recomputed at every call

    def actor(self, in_key="observation", n_in=OBS):
        return actor(in_key, n_in)

    def critic(self, in_key="observation", n_in=OBS):
        return critic(in_key, n_in)

    def make_batch(self):
        return replay_batch()

    def actor_terms(self, loss, out):
        return [self.names(loss)["actor"]]  # no entropy term

    def test_precomputed_entries_are_used_and_not_recomputed(self):
        """TorchRL's DDPG has no precomputed target: a stale ``value_target`` is ignored."""
        loss = self.make_loss()
        batch = self.make_batch()
        stale = batch.clone().set("value_target", torch.full((*batch.shape, 1), 1e3))
        assert_same(run(loss, stale).exclude("td_error"), run(loss, batch.clone()).exclude("td_error"))

    def test_input_keeps_its_entries_and_gains_only_what_torchrl_writes(self):
        loss = self.make_loss()
        batch = self.make_batch()
        before = batch.clone()
        out = run(loss, batch)
        assert set(batch.keys(True, True)) == set(before.keys(True, True)) | {"td_error"}
        torch.testing.assert_close(batch["td_error"], out["td_error"])
        assert_same(batch.exclude("td_error"), before)

    def test_in_keys_are_enough(self):
        """TorchRL's in-keys list two optional entries: ``priority_weight`` and the critic's
        inputs at ``s'``, of which ``("next", "action")`` is the target actor's output."""
        loss = self.make_loss()
        batch = self.make_batch()
        missing = {key for key in loss.in_keys if key not in batch.keys(True, True)}
        assert missing == {"priority_weight", ("next", "action")}
        assert_same(run(loss, batch.select(*loss.in_keys, strict=False)), run(loss, batch.clone()))

    def test_target_params_get_no_gradient(self):
        """The target parameters are buffers (TorchRL's): outside ``parameters()``, never in a graph."""
        loss = self.make_loss()
        targets = [loss.target_value_network_params]
        if self.loss_kwargs.get("delay_actor"):
            targets.append(loss.target_actor_network_params)
        total_loss(run(loss, self.make_batch())).backward()
        trained = {id(p) for p in loss.parameters()}
        for params in targets:
            for p in params.values(True, True):
                assert id(p) not in trained and not p.requires_grad and p.grad is None

    def test_functional_false_gives_the_same_losses(self):
        with pytest.raises(TypeError):  # TorchRL's DDPGLoss has no such argument
            self.make_loss(functional=False)


class TestDPGDelayedActorContract(TestDPGContract):
    loss_kwargs = {"delay_actor": True, "loss_function": "smooth_l1"}


# ---------------------------------------------------------------- drop-in
def test_constructor_signature_and_defaults_are_torchrls():
    ours, theirs = inspect.signature(DPGLoss).parameters, inspect.signature(TorchRLDDPGLoss).parameters
    assert list(ours) == list(theirs)
    for name, param in theirs.items():
        assert (ours[name].kind, ours[name].default) == (param.kind, param.default), name
    assert DDPGLoss is DPGLoss and LOSS_NAMES["DDPGLoss"] == LOSS_NAMES["DPGLoss"]


def test_tensor_keys_out_keys_estimator_and_in_keys_are_torchrls():
    ours, theirs = DPGLoss(actor(), critic()), TorchRLDDPGLoss(actor(), critic())
    fields = lambda keys: [(f.name, f.default) for f in dataclasses.fields(keys)]  # noqa: E731
    assert fields(ours.tensor_keys) == fields(theirs.tensor_keys)
    assert ours.out_keys == theirs.out_keys
    assert ours.in_keys == theirs.in_keys
    assert ours.default_value_estimator == theirs.default_value_estimator == ValueEstimators.TD0
    assert (ours.delay_actor, ours.delay_value, ours.loss_function) == (False, True, "l2")
    assert sorted(ours.state_dict()) == sorted(theirs.state_dict())
    with pytest.raises(TypeError):
        DPGLoss(actor(), critic(), gamma=0.9)


def _pair(**kwargs):
    """Ours and TorchRL's loss on the same networks (shared parameters), the trained networks
    moved away from the targets (so that targets and trained parameters differ)."""
    torch.manual_seed(0)
    a, q = actor(), critic()
    ours, theirs = DPGLoss(a, q, **kwargs), TorchRLDDPGLoss(a, q, **kwargs)
    with torch.no_grad():
        for p in [*a.parameters(), *q.parameters()]:
            p.add_(0.1 * torch.randn_like(p))
    return ours, theirs


def _grads(loss, key, batch):
    out = loss(batch)
    params = [p for p in loss.parameters()]
    grads = torch.autograd.grad(out[key].sum(), params, allow_unused=True)
    return out, [torch.zeros_like(p) if g is None else g for p, g in zip(params, grads, strict=True)]


@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"reduction": "none"},
        {"reduction": "sum", "loss_function": "smooth_l1"},
        {"loss_function": "l1", "delay_actor": True},
        {"delay_value": False},
        {"delay_actor": True, "delay_value": False},
    ],
)
def test_losses_metrics_and_gradients_equal_torchrls(kwargs):
    ours, theirs = _pair(**kwargs)
    batch = replay_batch()
    for key in ("loss_actor", "loss_value"):
        (out, grads), (expected, expected_grads) = _grads(ours, key, batch.clone()), _grads(theirs, key, batch.clone())
        assert set(out.keys()) == set(expected.keys())
        assert_same(out.detach(), expected.detach())
        for got, want in zip(grads, expected_grads, strict=True):
            torch.testing.assert_close(got, want)


@pytest.mark.parametrize("value_type", [ValueEstimators.TD1, ValueEstimators.TDLambda])
def test_other_estimators_equal_torchrls(value_type):
    ours, theirs = _pair()
    ours.make_value_estimator(value_type, gamma=0.9)
    theirs.make_value_estimator(value_type, gamma=0.9)
    batch = replay_batch()
    assert_same(ours(batch.clone()).detach(), theirs(batch.clone()).detach())


def test_priority_weights_and_a_torchrl_estimator_instance():
    ours, theirs = _pair()
    batch = replay_batch()
    batch.set("priority_weight", torch.rand(batch.shape))
    assert_same(ours(batch.clone()).detach(), theirs(batch.clone()).detach())
    # TorchRL's TD0 on our actor-critic, with TorchRL's target-parameter call; ours plugged in as an instance
    ours.make_value_estimator(TD0Estimator(gamma=0.99, value_network=ours.actor_critic))
    assert_same(ours(batch.clone()).detach(), theirs(batch.clone()).detach())
    ours.make_value_estimator(TD0(gamma=0.99, value_network=ours.actor_critic))
    assert_same(ours(batch.clone()).detach(), theirs(batch.clone()).detach())


@pytest.mark.parametrize("separate_losses", [False, True])
def test_shared_trunk_equals_torchrls(separate_losses):
    """Actor and critic heads on one trunk (TorchRL's ActorValueOperator): the tensordict path."""
    from tensordict.nn import TensorDictModule
    from torchrl.modules import ActorValueOperator

    torch.manual_seed(0)
    trunk = TensorDictModule(nn.Sequential(nn.Linear(OBS, 8), nn.Tanh()), ["observation"], ["hidden"])
    operator = ActorValueOperator(trunk, actor("hidden", 8), critic("hidden", 8))
    a, q = operator.get_policy_operator(), operator.get_value_operator()
    ours = DPGLoss(a, q, separate_losses=separate_losses, delay_actor=True)
    theirs = TorchRLDDPGLoss(a, q, separate_losses=separate_losses, delay_actor=True)
    assert not ours._lean
    batch = replay_batch()
    for key in ("loss_actor", "loss_value"):
        (out, grads), (expected, expected_grads) = _grads(ours, key, batch.clone()), _grads(theirs, key, batch.clone())
        assert_same(out.detach(), expected.detach())
        for got, want in zip(grads, expected_grads, strict=True):
            torch.testing.assert_close(got, want)


def test_lean_and_tensordict_paths_agree():
    lean, _ = _pair(delay_actor=True)
    assert lean._lean
    general = deepcopy(lean)
    general.__dict__["_lean"] = False
    batch = replay_batch()
    for key in ("loss_actor", "loss_value"):
        (out, grads), (expected, expected_grads) = _grads(lean, key, batch.clone()), _grads(general, key, batch.clone())
        assert_same(out.detach(), expected.detach())
        for got, want in zip(grads, expected_grads, strict=True):
            torch.testing.assert_close(got, want)
    # the critic's parameters are left requiring grad after the actor loss froze them
    assert all(p.requires_grad for p in lean.value_network_params.values(True, True))


# ---------------------------------------------------------------- the algorithm
def test_target_cuts_the_bootstrap_at_terminations_only():
    """y = r + gamma (1 - terminated) Q'(s', mu'(s')): truncated steps bootstrap."""
    ours, _ = _pair(delay_actor=True)
    ours.make_value_estimator(gamma=0.9)
    batch = replay_batch()
    done, terminated = batch["next", "done"], batch["next", "terminated"]
    assert terminated.any() and (done & ~terminated).any()
    out = DPGLoss.forward(ours, batch.clone())
    with torch.no_grad(), ours.target_actor_network_params.to_module(ours.actor_network):
        next_action = ours.actor_network(batch["next"].select("observation").clone())["action"]
    with torch.no_grad(), ours.target_value_network_params.to_module(ours.value_network):
        q_next = ours.value_network(TensorDict({"observation": batch["next", "observation"], "action": next_action}, batch.shape))
    expected = batch["next", "reward"] + 0.9 * (~terminated).float() * q_next["state_action_value"]
    torch.testing.assert_close(out["target_value"], expected.squeeze(-1))


def test_actor_gradient_is_dq_da_times_dmu_dtheta():
    """The deterministic policy gradient: d(-Q(s, mu(s)))/d theta = -dQ/da . dmu/dtheta."""
    torch.manual_seed(0)
    linear = nn.Linear(OBS, ACT_DIM)
    a = deterministic_actor(linear, Bounded(-1e6, 1e6, (ACT_DIM,)), squash=False)
    q_net = nn.Linear(OBS + ACT_DIM, 1)
    loss = DPGLoss(a, state_action_value_critic(q_net), reduction="sum")
    batch = replay_batch()
    loss(batch)["loss_actor"].backward()
    dq_da = q_net.weight[0, OBS:].detach()  # a linear critic: dQ/da is its action weights
    expected = -torch.einsum("a,bto->ao", dq_da, batch["observation"])
    torch.testing.assert_close(linear.weight.grad, expected)
    assert q_net.weight.grad is None


def test_soft_and_hard_updates_move_the_target_parameters():
    ours, _ = _pair(delay_actor=True)
    updater = SoftUpdate(ours, tau=0.25)  # (its construction copies the trained parameters to the targets)
    with torch.no_grad():
        for p in ours.value_network_params.values(True, True):
            p.add_(0.1)
    before = ours.target_value_network_params.clone()
    live = ours.value_network_params.detach().clone()
    updater.step()
    for key, value in ours.target_value_network_params.items(True, True):
        torch.testing.assert_close(value, 0.75 * before[key] + 0.25 * live[key])
    # the loss sees the update at once (its target networks hold the same tensors)
    batch = replay_batch()
    updated = ours(batch.clone())["target_value"]
    HardUpdate(ours, value_network_update_interval=1).step()
    for key, value in ours.target_value_network_params.items(True, True):
        torch.testing.assert_close(value, live[key])
    assert not torch.allclose(ours(batch.clone())["target_value"], updated)


def test_target_networks_follow_a_move_to_another_device_and_a_state_dict():
    ours, theirs = _pair(delay_actor=True)
    batch = replay_batch()
    expected = theirs(batch.clone()).detach()
    ours(batch.clone())  # builds the target networks
    ours.to("cpu")  # LossModule._apply drops the cached target networks with the moved tensors
    assert_same(ours(batch.clone()).detach(), expected)
    other, _ = _pair(delay_actor=True)
    other(batch.clone())
    with torch.no_grad():
        for p in other.target_value_network_params.values(True, True):
            p.add_(1.0)
    other.load_state_dict(ours.state_dict())  # in place: the target networks see it
    assert_same(other(batch.clone()).detach(), expected)


def test_fused_soft_update_equals_torchrls():
    ours, _ = _pair(delay_actor=True)
    other = deepcopy(ours)
    fused, reference = FusedSoftUpdate(ours, tau=0.1), SoftUpdate(other, tau=0.1)
    assert isinstance(fused, SoftUpdate)
    for step in range(3):
        with torch.no_grad():
            for loss in (ours, other):
                torch.manual_seed(step)
                for p in loss.parameters():
                    p.add_(torch.randn_like(p))
        fused.step()
        reference.step()
        for name in ("target_actor_network_params", "target_value_network_params"):
            assert_same(getattr(ours, name), getattr(other, name))


@pytest.mark.parametrize("updater", [FusedSoftUpdate, SoftUpdate])
def test_bf16_targets_follow_the_soft_update(updater):
    """Under bf16 autocast the TD target reads the target networks as they are after each Polyak
    step (TorchRL's SoftUpdate writes them through ``.data``, which no version counter sees):
    with tau=1 the targets become the online networks, and so does the target value."""
    from pg_modules.modules.precision import autocast

    torch.manual_seed(0)
    bf16 = torch.bfloat16
    actor = deterministic_actor(autocast(mlp(OBS, ACT_DIM), bf16), Bounded(-1.0, 1.0, (ACT_DIM,)))
    critic = state_action_value_critic(autocast(mlp(OBS + ACT_DIM, 1), bf16))
    loss = DPGLoss(actor, critic, delay_actor=True, delay_value=True).make_value_estimator(gamma=0.99)
    batch = replay_batch().reshape(-1)
    before = loss.loss_value(batch.clone())[1]["target_value"]
    with torch.no_grad():
        for p in loss.parameters():
            p.add_(0.5 * torch.randn_like(p))
    updater(loss, tau=1.0).step()
    after = loss.loss_value(batch.clone())[1]["target_value"]
    twin = DPGLoss(actor, critic, delay_actor=False, delay_value=False).make_value_estimator(gamma=0.99)
    online = twin.loss_value(batch.clone())[1]["target_value"]  # the target from the online networks
    assert not torch.equal(after, before)
    torch.testing.assert_close(after, online)


def test_losses_train_a_one_step_bandit():
    """Q learns r(a) = -(a - 0.5)^2 and mu climbs it to a = 0.5 (terminal steps: y = r)."""
    torch.manual_seed(0)
    spec = Bounded(-1.0, 1.0, (1,))
    a = deterministic_actor(mlp(OBS, 1), spec)
    loss = DPGLoss(a, state_action_value_critic(nn.Sequential(nn.Linear(OBS + 1, 32), nn.ReLU(), nn.Linear(32, 1))))
    optim = torch.optim.Adam(loss.parameters(), lr=1e-2)
    for _ in range(400):
        action = spec.rand((64,))
        batch = TensorDict(
            {
                "observation": torch.zeros(64, OBS),
                "action": action,
                "next": {
                    "observation": torch.zeros(64, OBS),
                    "reward": -((action - 0.5) ** 2),
                    "done": torch.ones(64, 1, dtype=torch.bool),
                    "terminated": torch.ones(64, 1, dtype=torch.bool),
                },
            },
            [64],
        )
        optim.zero_grad()
        total_loss(loss(batch)).backward()
        optim.step()
    with torch.no_grad():
        greedy = a(TensorDict({"observation": torch.zeros(1, OBS)}, [1]))["action"]
    assert abs(float(greedy) - 0.5) < 0.1


def test_a_stored_action_that_requires_grad_sends_no_gradient_to_the_actor():
    """A batch whose action is an actor's output with its graph (``mu(s)`` not under no_grad):
    TorchRL detaches the batch before the critic and the actor read it, so ``loss_value`` reaches
    the critic alone and ``loss_actor`` the actor alone; ours does the same."""
    ours, theirs = _pair()
    batch = replay_batch()
    with torch.no_grad():
        base = ours.actor_network(batch.clone())["action"]
    scale = torch.ones((), requires_grad=True)  # stands for the actor's graph behind the stored action
    for loss in (ours, theirs):
        data = batch.clone()
        data.set("action", base * scale)
        out = loss(data)
        (grad,) = torch.autograd.grad(out["loss_value"] + out["loss_actor"], [scale], allow_unused=True)
        assert grad is None or grad.abs().item() == 0.0
