"""The optimizer of a run and what its steps need: one flat parameter, its gradient norm and clipping.

Example:
    >>> from omegaconf import OmegaConf
    >>> net = torch.nn.Linear(3, 2)
    >>> flat = flatten_parameters(net.parameters())
    >>> optimizer = make_optimizer(OmegaConf.create({"name": "sgd", "lr": 0.1}), [flat])
    >>> net(torch.ones(1, 3)).sum().backward()
    >>> float(clip_grad_norm([flat], 1.0)) > 1.0
    True
    >>> optimizer.step()
"""

from __future__ import annotations

import functools
import math

import torch

__all__ = [
    "OPTIMIZERS",
    "RMSprop",
    "make_optimizer",
    "flatten_parameters",
    "flat_optimizer_state",
    "clip_grad_norm",
    "NORM_CHUNK",
]

#: ``optim.name`` values
OPTIMIZERS = ("adam", "rmsprop", "sgd")


def make_optimizer(cfg, params, *, fused: bool = False) -> torch.optim.Optimizer:
    """Builds the optimizer of an ``optim`` config.

    Args:
        cfg: ``name`` (``adam``: ``lr``, ``eps``; ``rmsprop``: ``lr``, ``alpha`` = decay, ``eps``;
            ``sgd``: ``lr``).
        params: parameters, or parameter groups (dicts, each may set its own ``lr``).
        fused: PyTorch's fused kernel where the optimizer has one (Adam, SGD; on the CPU too),
            else the multi-tensor ``foreach`` one. A fused step bumps the parameters' version
            counters as the other kernels do.

    Returns:
        The optimizer.

    Example:
        >>> from omegaconf import OmegaConf
        >>> cfg = OmegaConf.create({"name": "rmsprop", "lr": 1e-4, "alpha": 0.99, "eps": 1e-5})
        >>> make_optimizer(cfg, [torch.nn.Parameter(torch.zeros(1))]).defaults["alpha"]
        0.99
    """
    params = list(params)
    tensors = sum(len(group["params"]) if isinstance(group, dict) else 1 for group in params)
    # foreach: one kernel per step for all parameters, a single (flat) tensor on the plain path;
    # fused: one kernel for the whole update; None leaves PyTorch's default (docs/design.md)
    foreach = tensors > 1
    kernel_foreach, kernel_fused = (None, True) if fused else (foreach, None)
    optimizer: torch.optim.Optimizer
    if cfg.name == "adam":
        optimizer = torch.optim.Adam(params, lr=cfg.lr, eps=cfg.eps, foreach=kernel_foreach, fused=kernel_fused)
    elif cfg.name == "rmsprop":
        return RMSprop(params, lr=cfg.lr, alpha=cfg.alpha, eps=cfg.eps)
    elif cfg.name == "sgd":
        optimizer = torch.optim.SGD(params, lr=cfg.lr, foreach=kernel_foreach, fused=kernel_fused)
    else:
        raise ValueError(f"optim.name must be one of {OPTIMIZERS}, got {cfg.name!r}")
    if fused:
        optimizer.register_step_post_hook(_bump_parameter_versions)
    return optimizer


class RMSprop(torch.optim.RMSprop):
    """:class:`torch.optim.RMSprop` (no momentum, centering or weight decay) that computes the
    same steps, bit for bit, without the slow path of MKL's square root.

    PyTorch's CPU ``sqrt`` goes through MKL, which takes 4x as long where an entry is 0 and 24x
    where it is subnormal; a squared-gradient average has many such entries (weights of ReLU units
    that never fire get no gradient: 26% of A2C's on Pong). The step takes ``sqrt(max(v, tiny))``
    for ``sqrt(v)``, ``tiny`` the dtype's smallest normal number, wherever ``eps + sqrt(tiny)``
    rounds to ``eps`` (float32: ``eps >= 2**-38``): there ``sqrt(v) + eps`` is ``eps`` for every
    ``v`` below ``tiny``, with or without the floor. A smaller ``eps`` steps as PyTorch's does.
    The state (``step``, ``square_avg``) and its state dict are PyTorch's. Measured:
    ``benchmarks/optimizer_step.py``; why: ``docs/design.md``, "RMSprop's square root".

    Args:
        params: parameters, or parameter groups (dicts, each may set its own ``lr``, ``alpha``, ``eps``).
        lr (float): the learning rate. Defaults to 1e-2.
        alpha (float): the decay of the squared-gradient average. Defaults to 0.99.
        eps (float): added to the average's square root. Defaults to 1e-8.

    Example:
        >>> p = torch.nn.Parameter(torch.ones(3))
        >>> ours, theirs = RMSprop([p], lr=0.1), torch.optim.RMSprop([q := p.detach().clone().requires_grad_()], lr=0.1)
        >>> p.grad, q.grad = torch.tensor([0.0, 1e-30, 2.0]), torch.tensor([0.0, 1e-30, 2.0])
        >>> ours.step(); theirs.step()
        >>> torch.equal(p, q), torch.equal(ours.state[p]["square_avg"], theirs.state[q]["square_avg"])
        (True, True)
    """

    def __init__(self, params, lr: float = 1e-2, alpha: float = 0.99, eps: float = 1e-8):
        super().__init__(params, lr=lr, alpha=alpha, eps=eps)
        #: per parameter, the buffer each step's ``sqrt(v) + eps`` is written to (not state: the
        #: same steps without it; a fresh 6.8 MB tensor per step cost its page faults)
        self._scratch: dict[torch.Tensor, torch.Tensor] = {}

    def add_param_group(self, param_group: dict) -> None:
        """PyTorch's, refusing what this step does not compute (a group's own momentum, centering,
        weight decay, maximize, differentiable or capturable steps, complex parameters)."""
        super().add_param_group(param_group)
        group = self.param_groups[-1]
        for option in ("momentum", "centered", "weight_decay", "maximize", "differentiable", "capturable"):
            if group[option]:
                raise ValueError(f"RMSprop: {option}={group[option]!r} is not supported (use torch.optim.RMSprop)")
        if any(torch.is_complex(param) for param in group["params"]):
            raise ValueError("RMSprop: complex parameters are not supported (use torch.optim.RMSprop)")

    @torch.no_grad()
    def step(self, closure=None):
        """One step of every parameter that has a gradient; ``closure`` re-evaluates the loss (returned)."""
        loss = None
        if closure is not None:
            with torch.enable_grad():
                loss = closure()
        for group in self.param_groups:
            lr, alpha, eps = group["lr"], group["alpha"], group["eps"]
            for param in group["params"]:
                grad = param.grad
                if grad is None:
                    continue
                state = self.state[param]
                if not state:  # as PyTorch's RMSprop starts them
                    state["step"] = torch.tensor(0.0)
                    state["square_avg"] = torch.zeros_like(param, memory_format=torch.preserve_format)
                state["step"] += 1
                square_avg = state["square_avg"]
                square_avg.mul_(alpha).addcmul_(grad, grad, value=1 - alpha)
                root = self._scratch.get(param)
                if root is None or (root.shape, root.dtype, root.device) != (
                    square_avg.shape,
                    square_avg.dtype,
                    square_avg.device,
                ):
                    root = self._scratch[param] = torch.empty_like(square_avg)
                if _absorbs_root_of_tiny(eps, square_avg.dtype):
                    torch.clamp_min(square_avg, torch.finfo(square_avg.dtype).tiny, out=root).sqrt_()
                else:
                    torch.sqrt(square_avg, out=root)
                param.addcdiv_(grad, root.add_(eps), value=-lr)
        return loss


@functools.cache
def _absorbs_root_of_tiny(eps: float, dtype: torch.dtype) -> bool:
    """Whether ``eps + sqrt(tiny)`` rounds to ``eps`` in ``dtype`` (``tiny``: its smallest normal number)."""
    eps_tensor = torch.tensor(eps, dtype=dtype)
    return bool(eps_tensor + math.sqrt(torch.finfo(dtype).tiny) == eps_tensor)


def _bump_parameter_versions(optimizer, args, kwargs) -> None:
    """Bumps the version counters of ``optimizer``'s parameters after a fused step, which writes
    them in place without doing so: whatever is keyed on versions (the bf16 weight copy of
    :class:`~pg_modules.modules.precision.LowPrecision`, autograd's saved-tensor checks) then sees
    the change (docs/design.md, "Fused optimizer steps and version counters")."""
    torch.autograd.graph.increment_version([p for group in optimizer.param_groups for p in group["params"]])


def flatten_parameters(params) -> torch.nn.Parameter | None:
    """Moves ``params`` into one contiguous flat parameter, and their gradients into its ``.grad``.

    Every parameter's ``.data`` and ``.grad`` become views into the returned parameter and its
    gradient (the modules keep their own parameters), so an optimizer and gradient clipping given
    ``[flat]`` do one tensor operation where they did one per parameter, with the same steps
    except that a parameter that gets no gradient in a backward pass sees a zero one
    (docs/design.md, "Flat parameters"). The gradients must be zeroed in place
    (``flat.grad.zero_()``), never set to ``None``.

    Args:
        params: the parameters (those that do not require grad are left alone).

    Returns:
        The flat parameter, or ``None`` (nothing done) when fewer than two parameters require
        grad, or when they do not share a dtype and a device.

    Example:
        >>> net = torch.nn.Linear(3, 2)
        >>> flat = flatten_parameters(net.parameters())
        >>> flat.shape, net.weight.data_ptr() == flat.data_ptr()
        (torch.Size([8]), True)
        >>> net(torch.ones(1, 3)).sum().backward()
        >>> bool(torch.equal(flat.grad[-2:], torch.ones(2)))  # the bias's gradient, in place
        True
    """
    params = [p for p in params if p.requires_grad]
    if len(params) < 2 or len({(p.dtype, p.device) for p in params}) > 1:
        return None
    flat = torch.nn.Parameter(torch.cat([p.detach().reshape(-1) for p in params]))
    flat.grad = torch.zeros_like(flat)
    values, grads = flat.detach(), flat.grad
    offset = 0
    for p in params:
        n = p.numel()
        # the same Python object, now a parameter over the flat storage (swap_tensors) that
        # shares its version counter: an optimizer's in-place step on the flat parameter counts
        # as a change of every parameter (autograd's checks, caches keyed on versions)
        torch.utils.swap_tensors(p, torch.nn.Parameter(values[offset : offset + n].view_as(p)))
        p.grad = grads[offset : offset + n].view_as(p)
        offset += n
    return flat


def flat_optimizer_state(state: dict, sizes: list[int]) -> dict | None:
    """Lays out an optimizer state dict saved over separate parameters for their flat parameter.

    A resume of a checkpoint written before the parameters were flattened goes on with its
    optimizer state this way.

    Args:
        state: the saved state dict (one group, its parameters in :func:`flatten_parameters`' order).
        sizes: the number of elements of each parameter.

    Returns:
        The state dict of the flat parameter: each per-element entry (Adam's moments, RMSprop's
        square averages) concatenated, each scalar (``step``) taken from the first parameter
        where they agree; ``None`` when ``state`` is not such a dict.

    Example:
        >>> saved = {"state": {0: {"square_avg": torch.ones(2, 2)}, 1: {"square_avg": torch.zeros(3)}},
        ...          "param_groups": [{"lr": 0.1, "params": [0, 1]}]}
        >>> flat = flat_optimizer_state(saved, [4, 3])
        >>> flat["state"][0]["square_avg"].tolist(), flat["param_groups"][0]["params"]
        ([1.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0], [0])
    """
    groups = state.get("param_groups", [])
    if len(groups) != 1 or len(groups[0]["params"]) != len(sizes) or len(sizes) < 2:
        return None
    ids, per_param = groups[0]["params"], state.get("state", {})
    entries = [per_param.get(i, {}) for i in ids]
    flat_entry = {}
    for key in entries[0]:
        values = [entry.get(key) for entry in entries]
        if any(not isinstance(value, torch.Tensor) for value in values):
            return None
        if all(value.numel() == size for value, size in zip(values, sizes, strict=True)):
            flat_entry[key] = torch.cat([value.reshape(-1) for value in values])
        elif all(value.numel() == 1 and torch.equal(value, values[0]) for value in values):
            flat_entry[key] = values[0]
        else:
            return None
    if any(set(entry) != set(entries[0]) for entry in entries):
        return None
    return {"state": {0: flat_entry} if flat_entry else {}, "param_groups": [{**groups[0], "params": [0]}]}


@torch.no_grad()
def clip_grad_norm(params: list[torch.nn.Parameter], max_norm: float) -> torch.Tensor:
    """:func:`torch.nn.utils.clip_grad_norm_` (2-norm), written out for a single tensor (a flat parameter).

    Args:
        params: the parameters whose gradients are clipped in place.
        max_norm: the largest 2-norm of all their gradients together (``inf``: none).

    Returns:
        The norm before clipping.

    Example:
        >>> p = torch.nn.Parameter(torch.zeros(2)); p.grad = torch.tensor([3.0, 4.0])
        >>> float(clip_grad_norm([p], 1.0)), [round(g, 4) for g in p.grad.tolist()]
        (5.0, [0.6, 0.8])
    """
    if len(params) != 1 or params[0].grad is None:
        return torch.nn.utils.clip_grad_norm_(params, max_norm).detach()
    grad = params[0].grad
    norm = _vector_norm(grad.view(-1))
    if max_norm != math.inf:
        grad.mul_((max_norm / (norm + 1e-6)).clamp_(max=1.0))
    return norm


#: elements per partial norm of :func:`_vector_norm`
NORM_CHUNK = 4096


def _vector_norm(flat: torch.Tensor) -> torch.Tensor:
    """Returns the 2-norm of a 1-d tensor: the norm of the norms of its chunks of :data:`NORM_CHUNK`
    elements when it has more than 16 of them, which keeps float32 accurate on millions of
    entries (docs/design.md, "Gradient norm of a flat parameter").

    Example:
        >>> flat = torch.full((100_000,), 0.5)
        >>> round(float(_vector_norm(flat)), 3)
        158.114
    """
    chunks = flat.numel() // NORM_CHUNK
    if chunks <= 16:
        return torch.linalg.vector_norm(flat)
    whole = chunks * NORM_CHUNK
    partial = torch.linalg.vector_norm(flat[:whole].view(chunks, NORM_CHUNK), dim=1)
    return torch.linalg.vector_norm(torch.cat([partial, torch.linalg.vector_norm(flat[whole:]).view(1)]))
