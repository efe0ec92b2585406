"""TorchRL's loss-module contract, written once for every pg_modules loss.

A test class inherits :class:`LossContract` and provides three hooks:

* ``make_loss(self, critic=True, **kwargs)``: a fresh loss (``critic`` selects whether it has one);
* ``make_batch(self)``: a ``[B, T]`` tensordict the loss can consume;
* ``critic_loss_keys`` / ``actor_loss_keys``: which ``loss_*`` entries train which network.

The checks mirror TorchRL's own loss tests (test/objectives in pytorch/rl).
"""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDictBase
from torchrl.objectives.utils import ValueEstimators

from pg_modules.objectives import total_loss


def _assert_same(a: TensorDictBase, b: TensorDictBase):
    assert set(a.keys(True, True)) == set(b.keys(True, True))
    for key in a.keys(True, True):
        torch.testing.assert_close(a.get(key), b.get(key))


class LossContract:
    actor_loss_keys: tuple[str, ...] = ("loss_actor",)
    critic_loss_keys: tuple[str, ...] = ("loss_critic",)

    def make_loss(self, critic: bool = True, **kwargs):  # pragma: no cover - provided by subclasses
        raise NotImplementedError

    def make_batch(self) -> TensorDictBase:  # pragma: no cover
        raise NotImplementedError

    # --------------------------------------------------------------- keys
    def test_unknown_key_in_set_keys_raises(self):
        with pytest.raises(ValueError):
            self.make_loss().set_keys(definitely_not_a_key="x")

    def test_set_keys_renames_what_is_read_and_forwards_to_the_estimator(self):
        torch.manual_seed(0)
        loss = self.make_loss()
        batch = self.make_batch()
        expected = loss(batch.clone())
        renamed = batch.clone()
        renamed.rename_key_("action", "my_action")
        renamed.rename_key_(("next", "reward"), ("next", "my_reward"))
        loss.set_keys(action="my_action", reward="my_reward")
        assert "my_action" in loss.in_keys and ("next", "my_reward") in loss.in_keys
        assert loss.value_estimator.tensor_keys.reward == "my_reward"
        _assert_same(loss(renamed), expected)

    def test_in_keys_are_enough(self):
        loss = self.make_loss()
        batch = self.make_batch()
        _assert_same(loss(batch.select(*loss.in_keys)), loss(batch))

    def test_out_keys_match_the_output(self):
        loss = self.make_loss()
        assert set(loss(self.make_batch()).keys()) == set(loss.out_keys)

    def test_kwargs_call_equals_tensordict_call(self):
        loss = self.make_loss()
        batch = self.make_batch()
        kwargs = {"_".join(key) if isinstance(key, tuple) else key: batch.get(key) for key in loss.in_keys}
        outputs = loss(**kwargs)
        expected = loss(batch)
        for key, value in zip(loss.out_keys, outputs):
            torch.testing.assert_close(value, expected.get(key))

    # ---------------------------------------------------------- reduction
    def test_reduction(self):
        batch = self.make_batch()
        none, mean, total = (self.make_loss(reduction=r)(batch) for r in ("none", "mean", "sum"))
        for key in none.keys():
            if key.startswith("loss_"):
                assert none[key].shape == batch.shape, key
                torch.testing.assert_close(none[key].mean(), mean[key])
                torch.testing.assert_close(none[key].sum(), total[key])
                assert mean[key].shape == total[key].shape == torch.Size([])

    def test_metrics_are_detached(self):
        out = self.make_loss()(self.make_batch())
        for key, value in out.items():
            assert value.requires_grad == key.startswith("loss_"), key

    # ----------------------------------------------------------- gradients
    def _grads(self, loss, keys):
        loss.zero_grad(set_to_none=True)
        out = loss(self.make_batch())
        sum(out[k] for k in keys).backward()
        return {name: p.grad for name, p in loss.named_parameters()}

    def test_actor_loss_reaches_only_actor_params(self):
        loss = self.make_loss()
        grads = self._grads(loss, self.actor_loss_keys)
        for name, grad in grads.items():
            if name.startswith("actor_network_params"):
                assert grad is not None and grad.abs().sum() > 0, name
            else:
                assert grad is None or (grad == 0).all(), name

    def test_critic_loss_reaches_only_critic_params(self):
        loss = self.make_loss()
        grads = self._grads(loss, self.critic_loss_keys)
        for name, grad in grads.items():
            if name.startswith("critic_network_params"):
                assert grad is not None and grad.abs().sum() > 0, name
            else:
                assert grad is None or (grad == 0).all(), name

    def test_target_params_get_no_gradient(self):
        loss = self.make_loss()
        targets = [(name, p) for name, p in loss.named_parameters() if name.startswith("target_")]
        if not targets:
            pytest.skip(f"{type(loss).__name__} has no target networks")
        total_loss(loss(self.make_batch())).backward()
        for name, p in targets:
            assert p.grad is None, name

    # ------------------------------------------------------------ contract
    def test_input_is_not_mutated(self):
        loss = self.make_loss()
        batch = self.make_batch()
        before = batch.clone()
        loss(batch)
        _assert_same(batch, before)

    def test_state_dict_round_trip(self):
        loss = self.make_loss()
        batch = self.make_batch()
        loss(batch)  # materialise lazy state (the value estimator)
        other = self.make_loss()
        other.load_state_dict(loss.state_dict())
        _assert_same(other(batch), loss(batch))

    def test_every_value_estimator_works_or_raises_not_implemented(self):
        for value_type in ValueEstimators:
            loss = self.make_loss()
            try:
                loss.make_value_estimator(value_type)
            except NotImplementedError:
                continue
            out = loss(self.make_batch())
            assert torch.isfinite(total_loss(out)), value_type
        # and the loss's own default estimator always works
        loss = self.make_loss().make_value_estimator()
        assert torch.isfinite(total_loss(loss(self.make_batch())))

    def test_reset_parameters_recursive_changes_every_parameter(self):
        loss = self.make_loss()
        before = {name: p.detach().clone() for name, p in loss.named_parameters()}
        loss.reset_parameters_recursive()
        for name, p in loss.named_parameters():
            if before[name].numel() > 1 or before[name].abs().sum() > 0:
                assert not torch.equal(before[name], p.detach()), name
