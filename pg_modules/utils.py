"""Small helpers shared by the losses and the estimators.

Example:
    >>> from torch import nn
    >>> from tensordict import TensorDict
    >>> layer = nn.Linear(2, 1)
    >>> params = TensorDict.from_module(layer).detach().zero_()
    >>> with with_params(layer, params):
    ...     float(layer.weight.detach().sum())
    0.0
"""

from __future__ import annotations

from contextlib import nullcontext
from typing import cast

from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torch import Tensor, nn

__all__ = [
    "with_params",
    "params_installed",
    "tensor_module",
    "shared_value_head",
    "missing_package",
    "atomic_write_text",
    "fsync_path",
]


def missing_package(what: str, *modules: str, install: str) -> str | None:
    """``None`` when every one of ``modules`` imports, else one line: ``what`` needs the first that
    does not, why, and the command that installs it (for optional packages: loggers, video, Ray).

    Example:
        >>> missing_package("collector=ray", "json", install="pip install json") is None
        True
        >>> missing_package("logger=foo", "no_such_module_here", install="pip install foo")
        "logger=foo needs no_such_module_here, which does not import (No module named 'no_such_module_here'): pip install foo"
    """
    import importlib

    for module in modules:
        try:
            importlib.import_module(module)
        except ImportError as error:
            reason = (str(error).strip().splitlines() or [type(error).__name__])[0]
            return f"{what} needs {module}, which does not import ({reason}): {install}"
    return None


def with_params(module: nn.Module, params: TensorDictBase | None):
    """Context in which ``module`` runs with ``params`` (functional call); its own when ``None``.

    The one place for TorchRL's functional-parameters boilerplate
    (``params.to_module(module) if functional else nullcontext()``). Parameters that are
    already the module's own (a loss's functional parameters usually are: see
    :func:`params_installed`) are not swapped in and out.

    Example:
        >>> import torch
        >>> layer = nn.Linear(2, 1)
        >>> zeros = TensorDict.from_module(layer).apply(torch.zeros_like)
        >>> with with_params(layer, zeros):
        ...     layer(torch.ones(1, 2))
        tensor([[0.]])
    """
    if params is None or params_installed(module, params):
        return nullcontext()
    # the tensors as they are (TorchRL's losses' call): no Parameter built around a detached copy,
    # which a compiled graph could not do either
    return params.to_module(module, preserve_module_state=False)


def params_installed(module: nn.Module, params: TensorDictBase) -> bool:
    """Whether every leaf of ``params`` already *is* (the same object) the tensor ``module`` holds
    under that name, so that ``params.to_module(module)`` would swap each one for itself.

    A loss's own functional parameters (``TensorDict.from_module(..., as_module=True)``) are the
    module's parameters, and then the swap can be skipped. Anything but a plain ``TensorDict``
    (or a ``TensorDictParams`` over one) answers ``False``.

    Example:
        >>> layer = nn.Linear(2, 1)
        >>> params_installed(layer, TensorDict.from_module(layer)), params_installed(layer, TensorDict.from_module(layer).clone())
        (True, False)
    """
    td = getattr(params, "_param_td", params)
    if type(td) is not TensorDict:
        return False
    for name, value in td._tensordict.items():
        if isinstance(value, TensorDictBase):
            submodule = module._modules.get(name)
            if submodule is None or not params_installed(submodule, value):
                return False
        else:
            current: Tensor | None = module._parameters.get(name)
            if current is None:
                current = module._buffers.get(name)
            if current is not value:
                return False
    return True


def tensor_module(module: nn.Module, out_key) -> nn.Module | None:
    """``module.module`` when ``module`` is a plain ``TensorDictModule`` (or ``ValueOperator``)
    from one tensor entry to ``out_key`` with no hooks, so that calling it on that tensor is
    ``module``'s forward without the tensordict round trip (a select and a dispatch); else ``None``.

    Example:
        >>> from tensordict.nn import TensorDictModule
        >>> critic = TensorDictModule(nn.Linear(3, 1), in_keys=["observation"], out_keys=["state_value"])
        >>> tensor_module(critic, "state_value") is critic.module, tensor_module(critic, "action_value")
        (True, None)
    """
    from tensordict.nn import TensorDictModule
    from torchrl.modules import ValueOperator

    if type(module) not in (TensorDictModule, ValueOperator):
        return None
    assert isinstance(module, TensorDictModule)  # ValueOperator is one
    if len(module.in_keys) != 1 or list(module.out_keys) != [out_key] or isinstance(module.in_keys[0], tuple):
        return None
    if module._forward_hooks or module._forward_pre_hooks or getattr(module, "_kwargs", None) is not None:
        return None
    # TensorDictModule types it Callable (it may wrap a plain function); the networks pg_modules wraps are nn.Modules
    return cast(nn.Module, module.module)


def shared_value_head(actor: nn.Module, critic: nn.Module | None, value_key) -> tuple[NestedKey, nn.Module] | None:
    """The critic's head where ``actor`` and ``critic`` share a trunk.

    Args:
        actor: a policy (the policy half of a :class:`~torchrl.modules.ActorValueOperator`, say).
        critic: a critic, or ``None``.
        value_key: the critic's output key (``None``: no state-value critic, as QAC's).

    Returns:
        ``(trunk output key, critic head)`` when ``actor`` and ``critic`` are the policy and value
        halves of one operator (the same trunk module first) and the critic's head is a plain
        one-in one-out module writing ``value_key`` (:func:`tensor_module`); else ``None``.

    Example:
        >>> from tensordict.nn import TensorDictModule
        >>> from torchrl.modules import ActorValueOperator
        >>> operator = ActorValueOperator(
        ...     TensorDictModule(nn.Linear(4, 8), in_keys=["observation"], out_keys=["hidden"]),
        ...     TensorDictModule(nn.Linear(8, 2), in_keys=["hidden"], out_keys=["logits"]),
        ...     TensorDictModule(nn.Linear(8, 1), in_keys=["hidden"], out_keys=["state_value"]),
        ... )
        >>> key, head = shared_value_head(operator.get_policy_operator(), operator.get_value_operator(), "state_value")
        >>> key, head is operator.get_value_operator().module[1]
        ('hidden', True)
    """
    from tensordict.nn import TensorDictModuleBase, TensorDictSequential

    if value_key is None or not isinstance(critic, TensorDictSequential) or not isinstance(actor, TensorDictSequential):
        return None
    actor_parts, critic_parts = cast(nn.ModuleList, actor.module), cast(nn.ModuleList, critic.module)
    trunk = cast(TensorDictModuleBase, actor_parts[0])
    head = cast(TensorDictModuleBase, critic_parts[-1])
    if not (
        len(critic_parts) == 2
        and trunk is critic_parts[0]
        and len(trunk.out_keys) == 1
        and list(head.in_keys) == list(trunk.out_keys)
        and tensor_module(head, value_key) is not None
    ):
        return None
    return trunk.out_keys[0], head


def atomic_write_text(path, text: str) -> None:
    """Write ``text`` to ``path`` through a hidden temporary file beside it, fsynced, then
    renamed over ``path``: a kill leaves the old file or the new one, never half of either.

    Example:
        >>> import tempfile, pathlib
        >>> path = pathlib.Path(tempfile.mkdtemp()) / "status.json"
        >>> atomic_write_text(path, "{}"); path.read_text()
        '{}'
    """
    import os
    from pathlib import Path

    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "w") as file:
        file.write(text)
        file.flush()
        os.fsync(file.fileno())
    os.replace(tmp, path)


def fsync_path(path) -> None:
    """``fsync`` a file, or a folder (its entries: a rename in it is on disk); a file system
    that cannot (some refuse folders) is left as it is.

    Example:
        >>> import tempfile
        >>> fsync_path(tempfile.gettempdir())
    """
    import os

    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)
