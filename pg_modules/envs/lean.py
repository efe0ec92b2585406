"""What the lean vector envs share: a native vector env stepped directly, and the fused collector step.

Example:
    >>> from pg_modules.envs import GymVectorEnv
    >>> env = GymVectorEnv("CartPole-v1", num_envs=2)
    >>> isinstance(env, LeanVectorEnv)
    True
    >>> env.close()
"""

from __future__ import annotations

from typing import Any

from tensordict import TensorDict, TensorDictBase
from torchrl.envs import EnvBase

__all__ = ["LeanVectorEnv"]


class LeanVectorEnv(EnvBase):
    """Base of :class:`~pg_modules.envs.gym_vector.GymVectorEnv` and :class:`~pg_modules.envs.ale.AleVectorEnv`.

    A subclass sets ``self._env`` (the vector env it steps) and ``self._on_cpu`` (whether its
    outputs stay on the CPU) and implements TorchRL's ``_step``, ``_reset`` and ``_set_seed``.
    """

    _env: Any
    _on_cpu: bool

    def close(self, *, raise_if_closed: bool = True) -> None:
        self.is_closed = True
        self._env.close()

    def _fused_step(self, tensordict: TensorDictBase) -> TensorDictBase | None:
        """The first half of a fused ``step_and_maybe_reset``: ``_step``, its output set at ``"next"``.

        Args:
            tensordict (TensorDictBase): the root tensordict of the step.

        Returns:
            The ``"next"`` tensordict, or ``None`` where TorchRL's generic path must run instead (not
            a plain ``TensorDict`` of the env's batch size, a device other than the CPU, or a
            ``"_step"`` mask).
        """
        if (
            type(tensordict) is not TensorDict
            or tensordict.batch_size != self.batch_size
            or not self._on_cpu
            or "_step" in tensordict.keys()
        ):
            return None
        next_td = self._step(tensordict)
        tensordict._set_str("next", next_td, validated=True, inplace=False)
        return next_td
