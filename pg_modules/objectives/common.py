"""What every pg_modules loss shares: key forwarding, functional parameters, loss names.

Loss-key naming scheme (one for all our losses), next to TorchRL's names:

=================  =========================================================  ===============================
our key            meaning                                                    TorchRL's name for it
=================  =========================================================  ===============================
``loss_actor``     policy-gradient term ``-log pi(a|s) * A`` (or ``-Q(s, mu)``)  ``loss_actor`` (Reinforce, DDPG),
                                                                              ``loss_objective`` (A2C, PPO)
``loss_critic``    value regression ``c * d(V(s), target)``                   ``loss_value`` (Reinforce, DDPG),
                                                                              ``loss_critic`` (A2C, PPO)
``loss_entropy``   ``-c * H(pi(.|s))``                                        ``loss_entropy``
=================  =========================================================  ===============================

Every ``loss_*`` entry is reduced with ``reduction`` (``"none"`` keeps the batch
shape) and carries gradient; every other entry (``entropy``, ``advantage_mean`` ...)
is a detached scalar metric. The total loss to minimise is the sum of the
``loss_*`` entries (:func:`total_loss`).

Example:
    >>> import torch
    >>> from tensordict import TensorDict
    >>> total_loss(TensorDict({"loss_actor": torch.tensor(1.0), "loss_critic": torch.tensor(2.0),
    ...                        "entropy": torch.tensor(5.0)}, []))
    tensor(3.)
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.objectives import LossModule

from pg_modules.utils import with_params

__all__ = ["PolicyGradientLoss", "total_loss", "LOSS_PREFIX"]

LOSS_PREFIX = "loss_"


def total_loss(losses: TensorDictBase) -> torch.Tensor:
    """Sum of the ``loss_*`` entries of a loss module's output."""
    return sum(value for key, value in losses.items() if key.startswith(LOSS_PREFIX))


class PolicyGradientLoss(LossModule):
    """Base of our losses: TorchRL's :class:`~torchrl.objectives.LossModule` plus three helpers.

    * :attr:`ESTIMATOR_KEYS`, the one table of keys forwarded from the loss's
      ``tensor_keys`` to its value estimator (estimator key -> loss key). Keys that an
      estimator does not accept (TorchRL's have no ``mask``) are skipped, so TorchRL's
      estimators and ours plug in alike.
    * :meth:`_params`, the functional-parameters boilerplate: a context in which a
      network runs with the loss's (possibly functional) parameters.
    * :meth:`_reduce_losses`, the reduction of every ``loss_*`` entry (see the module
      docstring for the naming scheme).
    """

    #: estimator key -> attribute of this loss's ``tensor_keys`` that feeds it
    ESTIMATOR_KEYS = {
        "advantage": "advantage",
        "value_target": "value_target",
        "value": "value",
        "reward": "reward",
        "done": "done",
        "terminated": "terminated",
    }

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        estimator = self._value_estimator
        if estimator is not None:
            accepted = estimator._AcceptedKeys.__dataclass_fields__
            estimator.set_keys(
                **{
                    key: getattr(self.tensor_keys, attr)
                    for key, attr in self.ESTIMATOR_KEYS.items()
                    if key in accepted and hasattr(self.tensor_keys, attr)
                }
            )
        self._set_in_keys()

    def _set_in_keys(self) -> None:  # pragma: no cover - every subclass defines it
        raise NotImplementedError

    def _params(self, network_name: str):
        """Context running ``self.<network_name>`` with the loss's parameters for it."""
        params = getattr(self, f"{network_name}_params") if self.functional else None
        return with_params(getattr(self, network_name), params)

    def _reduce_losses(self, out: TensorDictBase, tensordict: TensorDictBase) -> TensorDictBase:
        """Reduce each ``loss_*`` entry with ``self.reduction`` (honouring TorchRL's loss masks)."""
        for key in list(out.keys()):
            if key.startswith(LOSS_PREFIX):
                out.set(key, self._reduce_loss(out.get(key), tensordict))
        return out
