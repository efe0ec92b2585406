"""TorchRL's loss-module contract, written once for every pg_modules loss.

A test class inherits :class:`LossContract` and sets:

* ``loss_class`` and ``loss_kwargs`` (constructor arguments of every loss the class builds);
* optionally ``actor(in_key, n_in)`` and ``critic(in_key, n_in)``: fresh networks reading
  ``in_key`` (default: a softmax policy and a ``V(s)`` critic; ``critic`` is only called
  when ``has_critic``);
* optionally ``has_critic`` (``False`` for a loss built without critic),
  ``renamed_fields`` (the ``tensor_keys`` renamed by the ``set_keys`` check) and
  ``precomputed_keys`` (the estimator outputs the loss takes from its input).

The checks mirror TorchRL's own loss tests (test/objectives in pytorch/rl): output names
from :data:`~pg_modules.objectives.base.LOSS_NAMES`, ``out_keys``, the keyword call and
``select_out_keys``, reductions, ``set_keys`` (forwarded to the estimator), precomputed
``advantage``/``value_target`` used and not recomputed, gradients only on the right
parameters (with a shared ``ActorValueOperator`` trunk and ``separate_losses`` too), the
input's entries left as they are, state-dict round trip, every ``ValueEstimators`` member,
``functional=False``, ``reset_parameters_recursive``.
"""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.modules import ActorValueOperator
from torchrl.objectives.utils import ValueEstimators

from pg_modules.objectives import LOSS_NAMES, total_loss
from tests.objectives.models import HIDDEN, OBS, batch_for, discrete_actor, state_value

NEXT_FIELDS = ("reward", "done", "terminated")


def assert_same(a: TensorDictBase, b: TensorDictBase):
    assert set(a.keys(True, True)) == set(b.keys(True, True))
    for key in a.keys(True, True):
        torch.testing.assert_close(a.get(key), b.get(key), msg=str(key))


def kwargs_of(loss, batch: TensorDictBase) -> dict:
    """The keyword arguments of a tensordict-free call (TorchRL's ``next_reward`` naming)."""
    present = set(batch.keys(True, True))
    return {"_".join(key) if isinstance(key, tuple) else key: batch.get(key) for key in loss.in_keys if key in present}


def run(loss, batch: TensorDictBase, **kwargs):
    """A seeded call (sampled entropies and actions repeat)."""
    torch.manual_seed(7)
    return loss(**kwargs) if kwargs else loss(batch)


class LossContract:
    loss_class: type
    loss_kwargs: dict = {}
    has_critic = True
    renamed_fields: tuple[str, ...] = ("action", "reward")
    precomputed_keys: tuple[str, ...] = ("advantage", "value_target")

    def actor(self, in_key="observation", n_in=OBS):
        return discrete_actor(in_key, n_in)

    def critic(self, in_key="observation", n_in=OBS):
        return state_value(in_key, n_in)

    def make_loss(self, **kwargs):
        torch.manual_seed(1)
        critic = self.critic() if self.has_critic else None
        return self.loss_class(self.actor(), critic, **{**self.loss_kwargs, **kwargs})

    def make_batch(self) -> TensorDictBase:
        torch.manual_seed(1)
        return batch_for(self.actor())

    def make_shared_loss(self, **kwargs):
        """A loss on an ``ActorValueOperator``: actor and critic heads on one trunk."""
        torch.manual_seed(1)
        trunk = TensorDictModule(nn.Sequential(nn.Linear(OBS, HIDDEN), nn.Tanh()), ["observation"], ["hidden"])
        head = self.critic("hidden", HIDDEN)
        operator = ActorValueOperator(trunk, self.actor("hidden", HIDDEN), head)
        loss = self.loss_class(operator.get_policy_operator(), operator.get_value_operator(), **{**self.loss_kwargs, **kwargs})
        return loss, trunk, head

    def names(self, loss) -> dict:
        return LOSS_NAMES[type(loss).__name__]

    def actor_terms(self, loss, out) -> list:
        return [key for key in (self.names(loss)["actor"], self.names(loss)["entropy"]) if key in out.keys()]

    def critic_term(self, loss) -> str:
        return self.names(loss)["critic"]

    # ------------------------------------------------------------------ names
    def test_loss_entries_carry_torchrls_names(self):
        loss = self.make_loss()
        out = run(loss, self.make_batch())
        names = self.names(loss)
        written = {key for key in out.keys() if key.startswith("loss_")}
        assert written <= set(names.values())
        assert names["actor"] in written
        assert (names["critic"] in written) == self.has_critic

    def test_out_keys_are_written_and_other_entries_are_metrics(self):
        loss = self.make_loss()
        out = run(loss, self.make_batch())
        assert set(loss.out_keys) <= set(out.keys())
        assert not [key for key in set(out.keys()) - set(loss.out_keys) if key.startswith("loss_")]

    def test_kwargs_call_returns_the_out_keys_in_order(self):
        loss = self.make_loss()
        batch = self.make_batch()
        outputs = run(loss, None, **kwargs_of(loss, batch))
        expected = run(loss, batch)
        assert isinstance(outputs, tuple) and len(outputs) == len(loss.out_keys)
        for key, value in zip(loss.out_keys, outputs, strict=True):
            torch.testing.assert_close(value, expected.get(key), msg=key)

    def test_select_out_keys(self):
        loss = self.make_loss()
        batch = self.make_batch()
        every = list(loss.out_keys)
        names = self.names(loss)
        selected = [names["actor"], names["critic"]] if self.has_critic else [names["actor"]]
        expected = run(loss, batch.clone())
        loss.select_out_keys(*selected)
        assert loss.out_keys == selected
        out = run(loss, batch.clone())
        assert not (set(every) - set(selected)) & set(out.keys())
        values = run(loss, None, **kwargs_of(loss, batch))
        values = values if isinstance(values, tuple) else (values,)
        assert len(values) == len(selected)
        for key, value in zip(selected, values, strict=True):
            torch.testing.assert_close(value, expected.get(key))
        loss.reset_out_keys()
        assert loss.out_keys == every

    # -------------------------------------------------------------- reduction
    def test_reduction(self):
        batch = self.make_batch()
        none, mean, total, default = (run(self.make_loss(reduction=r), batch.clone()) for r in ("none", "mean", "sum", None))
        for key in none.keys():
            if key.startswith("loss_"):
                assert none[key].shape == batch.shape, key
                torch.testing.assert_close(none[key].mean(), mean[key])
                torch.testing.assert_close(none[key].sum(), total[key])
                assert mean[key].shape == total[key].shape == torch.Size([])
        assert_same(default, mean)

    def test_bad_reduction_raises(self):
        with pytest.raises(ValueError, match="reduction"):
            self.make_loss(reduction="avg")

    def test_metrics_are_detached(self):
        out = run(self.make_loss(), self.make_batch())
        for key, value in out.items():
            assert value.requires_grad == key.startswith("loss_"), key

    # ------------------------------------------------------------------- keys
    def test_unknown_key_in_set_keys_raises(self):
        with pytest.raises(ValueError):
            self.make_loss().set_keys(definitely_not_a_key="x")

    def test_set_keys_renames_what_is_read_and_forwards_to_the_estimator(self):
        loss = self.make_loss()
        batch = self.make_batch()
        expected = run(loss, batch.clone())
        renamed = batch.clone()
        for field in self.renamed_fields:
            old = getattr(loss.tensor_keys, field)
            prefix = ("next",) if field in NEXT_FIELDS else ()
            renamed.rename_key_((*prefix, old), (*prefix, f"my_{field}"))
        loss.set_keys(**{field: f"my_{field}" for field in self.renamed_fields})
        estimator = loss.value_estimator
        accepted = estimator._AcceptedKeys.__dataclass_fields__
        for field in self.renamed_fields:
            prefix = ("next",) if field in NEXT_FIELDS else ()
            assert (*prefix, f"my_{field}") in [k if isinstance(k, tuple) else (k,) for k in loss.in_keys]
            for est_key, attr in loss.ESTIMATOR_KEYS.items():
                if attr == field and est_key in accepted:
                    assert getattr(estimator.tensor_keys, est_key) == f"my_{field}"
        assert_same(run(loss, renamed), expected)

    def test_in_keys_are_enough(self):
        loss = self.make_loss()
        batch = self.make_batch()
        assert_same(run(loss, batch.select(*loss.in_keys)), run(loss, batch.clone()))

    def test_precomputed_entries_are_used_and_not_recomputed(self, monkeypatch):
        loss = self.make_loss()
        batch = self.make_batch()
        computed = run(loss, batch.clone())
        given = batch.clone()
        torch.manual_seed(7)  # as run(): a policy-sampled bootstrap draws the same actions
        loss._estimate(given)  # what an epoch loop computes once per batch

        def not_again(*args, **kwargs):
            raise AssertionError("the estimator ran although the input had its outputs")

        monkeypatch.setattr(loss.value_estimator, "forward", not_again)
        sampled = ("entropy", self.names(loss)["entropy"])  # drawn after the estimator in `computed`
        assert_same(run(loss, given.clone()).exclude(*sampled), computed.exclude(*sampled))
        changed = given.clone()
        noise = torch.Generator().manual_seed(3)
        for key in self.precomputed_keys:  # not affine: normalize_advantage would undo that
            changed.set(key, changed.get(key) + torch.randn(changed.get(key).shape, generator=noise))
        out = run(loss, changed)
        names = self.names(loss)
        terms = [names["actor"]] if "advantage" in self.precomputed_keys else []
        terms += [names["critic"]] if "value_target" in self.precomputed_keys and self.has_critic else []
        for term in terms:
            assert not torch.allclose(out[term], computed[term]), term

    # -------------------------------------------------------------- gradients
    def _grads(self, loss, keys):
        loss.zero_grad(set_to_none=True)
        out = run(loss, self.make_batch())
        sum(out[k] for k in keys(out)).backward()
        return {name: p.grad for name, p in loss.named_parameters()}

    def test_actor_loss_reaches_only_actor_params(self):
        loss = self.make_loss()
        for name, grad in self._grads(loss, lambda out: self.actor_terms(loss, out)).items():
            if name.startswith("actor_network"):
                assert grad is not None and grad.abs().sum() > 0, name
            else:
                assert grad is None or (grad == 0).all(), name

    def test_critic_loss_reaches_only_critic_params(self):
        if not self.has_critic:
            assert not [key for key in run(self.make_loss(), self.make_batch()).keys() if key == "loss_critic"]
            return
        loss = self.make_loss()
        for name, grad in self._grads(loss, lambda out: [self.critic_term(loss)]).items():
            if name.startswith(loss.critic_name):
                assert grad is not None and grad.abs().sum() > 0, name
            else:
                assert grad is None or (grad == 0).all(), name

    @pytest.mark.parametrize("separate_losses", [False, True])
    def test_shared_trunk_learns_from_the_critic_unless_separate_losses(self, separate_losses):
        if not self.has_critic:
            pytest.skip("no critic")
        loss, trunk, head = self.make_shared_loss(separate_losses=separate_losses)
        out = run(loss, self.make_batch())
        trunk_params, head_params = list(trunk.parameters()), list(head.parameters())
        critic_grads = torch.autograd.grad(
            out[self.critic_term(loss)], trunk_params + head_params, allow_unused=True, retain_graph=True
        )
        reached = [g is not None and bool(g.abs().sum() > 0) for g in critic_grads]
        assert all(reached[len(trunk_params) :])  # the critic head always learns
        assert not any(reached[: len(trunk_params)]) if separate_losses else all(reached[: len(trunk_params)])
        actor_loss = sum(out[key] for key in self.actor_terms(loss, out))
        actor_grads = torch.autograd.grad(actor_loss, trunk_params, allow_unused=True)
        assert all(g is not None and g.abs().sum() > 0 for g in actor_grads)  # the trunk learns from the policy

    def test_target_params_get_no_gradient(self):
        loss = self.make_loss()
        targets = [(name, p) for name, p in loss.named_parameters() if name.startswith("target_")]
        if not targets:
            pytest.skip(f"{type(loss).__name__} has no target networks")
        total_loss(run(loss, self.make_batch())).backward()
        for name, p in targets:
            assert p.grad is None, name

    # --------------------------------------------------------------- contract
    def test_input_keeps_its_entries_and_gains_only_what_torchrl_writes(self):
        loss = self.make_loss()
        batch = self.make_batch()
        before = batch.clone()
        run(loss, batch)
        written = {}
        if loss.writes_estimates_to_input:  # TorchRL's ReinforceLoss leaves the estimates there
            probe = before.clone()
            loss._estimate(probe)
            written = {
                key: probe.get(key)
                for key in probe.keys(True, True)
                if key not in before.keys(True, True) or not torch.equal(probe.get(key), before.get(key))
            }
            assert written
        assert set(batch.keys(True, True)) == set(before.keys(True, True)) | set(written)
        for key in batch.keys(True, True):
            torch.testing.assert_close(batch.get(key), written[key] if key in written else before.get(key), msg=str(key))

    def test_state_dict_round_trip(self):
        loss = self.make_loss()
        batch = self.make_batch()
        run(loss, batch.clone())  # materialise lazy state (the value estimator)
        other = self.make_loss()
        with torch.no_grad():
            for p in other.parameters():
                p.add_(1.0)
        other.load_state_dict(loss.state_dict())
        assert_same(run(other, batch.clone()), run(loss, batch.clone()))

    def test_functional_false_gives_the_same_losses(self):
        batch = self.make_batch()
        assert_same(run(self.make_loss(functional=False), batch.clone()), run(self.make_loss(), batch.clone()))

    def test_every_value_estimator_works_or_raises_not_implemented(self):
        for value_type in ValueEstimators:
            loss = self.make_loss()
            try:
                loss.make_value_estimator(value_type)
            except NotImplementedError:
                continue
            out = run(loss, self.make_batch())
            assert torch.isfinite(total_loss(out)), value_type
        # and the loss's own default estimator always works
        loss = self.make_loss().make_value_estimator()
        assert torch.isfinite(total_loss(run(loss, self.make_batch())))

    def test_reset_parameters_recursive_changes_every_parameter(self):
        loss = self.make_loss()
        before = {name: p.detach().clone() for name, p in loss.named_parameters()}
        loss.reset_parameters_recursive()
        for name, p in loss.named_parameters():
            if before[name].numel() > 1 or before[name].abs().sum() > 0:
                assert not torch.equal(before[name], p.detach()), name
