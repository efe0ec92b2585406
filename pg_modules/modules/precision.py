"""Mixed precision for the actor and critic networks: bfloat16 autocast where it measures faster.

:func:`resolve_precision` turns the ``precision`` config value (:data:`PRECISIONS`) into a dtype
once per run: ``auto`` times a forward and backward of the network in float32 and under
bfloat16 autocast (:func:`time_precisions`) and takes bfloat16 where it is at least
:data:`AUTO_MARGIN` times faster (:func:`fastest_precision`), on devices with bfloat16
instructions (:func:`bf16_capable`: AMX or AVX-512 bf16 CPUs, CUDA GPUs with native bfloat16);
elsewhere float32. :func:`autocast` wraps a *network*
(the tensor ``nn.Module`` inside an actor's or critic's ``TensorDictModule``, or a shared trunk)
in :class:`Autocast`, which runs its forward under ``torch.autocast`` and returns float32
outputs: parameters, optimizer state and gradients stay float32, and everything around the
networks (distributions, losses, estimators, collected data) sees float32 tensors. float32
builds no wrapper. :func:`cpu_bf16_support` and :func:`machine_line` name the hardware a
figure came from.

Example:
    >>> import torch
    >>> from torch import nn
    >>> resolve_precision("float32", torch.device("cpu"))
    torch.float32
    >>> mlp = nn.Sequential(nn.Linear(4, 64), nn.Tanh(), nn.Linear(64, 2))
    >>> resolve_precision("auto", "cpu", network=mlp, example=torch.zeros(32, 4)) in (torch.float32, torch.bfloat16)
    True
    >>> net = autocast(nn.Linear(4, 2), torch.bfloat16)
    >>> net
    Autocast(
      dtype=torch.bfloat16
      (module): Linear(in_features=4, out_features=2, bias=True)
    )
    >>> out = net(torch.zeros(3, 4))
    >>> out.dtype, net.module.weight.dtype
    (torch.float32, torch.float32)
    >>> layer = nn.Linear(4, 2)
    >>> autocast(layer, torch.float32) is layer  # float32: no wrapper
    True
"""

from __future__ import annotations

import time

import torch
from torch import nn

__all__ = [
    "PRECISIONS",
    "AUTO_MARGIN",
    "THREADS_MARGIN",
    "BF16_SUPPORT",
    "cpu_has_amx",
    "cpu_bf16_support",
    "cuda_has_bf16",
    "bf16_capable",
    "cpu_model",
    "machine_line",
    "time_precisions",
    "time_threads",
    "time_calls",
    "fastest_precision",
    "fastest_threads",
    "resolve_precision",
    "autocast",
    "is_autocast",
    "Autocast",
]

#: values of the ``precision`` config key
PRECISIONS = ("auto", "float32", "bfloat16")
_DTYPES = {"float32": torch.float32, "bfloat16": torch.bfloat16}
#: how many times faster than float32 bfloat16 autocast must time for ``precision=auto`` to take it
AUTO_MARGIN = 1.1
#: how many times faster more torch threads must time for ``threads=auto`` to take them (a second
#: thread's gain must be worth the core the envs and other jobs then share with it)
THREADS_MARGIN = 1.25


def cpu_has_amx() -> bool:
    """Whether this CPU has AMX bfloat16 tiles (``amx_bf16`` and ``amx_tile``) that torch can use.

    Read from :func:`torch.cpu.get_capabilities` (torch >= 2.6; ``False`` where it is
    missing), then ``torch._C._cpu._init_amx()`` asks the kernel for the tile state
    (Linux needs that once per process; ``False`` if refused). Tests monkeypatch this
    function to take either branch of ``precision=auto``.

    Example:
        >>> isinstance(cpu_has_amx(), bool)
        True
    """
    get_capabilities = getattr(torch.cpu, "get_capabilities", None)
    if get_capabilities is None:
        return False
    try:
        capabilities = get_capabilities()
    except RuntimeError:
        return False
    if not (capabilities.get("amx_bf16", False) and capabilities.get("amx_tile", False)):
        return False
    init_amx = getattr(torch._C._cpu, "_init_amx", None)
    return bool(init_amx()) if init_amx is not None else True


#: :func:`cpu_bf16_support`'s answers, best first, and how :func:`machine_line` names them
BF16_SUPPORT = {"amx": "AMX bf16", "avx512_bf16": "AVX-512 bf16 (no AMX)", "none": "no bf16 instructions"}


def cpu_bf16_support() -> str:
    """What this CPU has for bfloat16 matrix work: ``"amx"`` (AMX tiles, Intel Sapphire Rapids
    and later), ``"avx512_bf16"`` (AVX-512 bf16 dot products without AMX: AMD Zen 4 and later,
    Intel Cooper Lake) or ``"none"`` (bf16 is emulated in float32).

    Read from :func:`torch.cpu.get_capabilities` (``"none"`` where it is missing) and
    :func:`cpu_has_amx`.

    Example:
        >>> cpu_bf16_support() in BF16_SUPPORT
        True
    """
    if cpu_has_amx():
        return "amx"
    get_capabilities = getattr(torch.cpu, "get_capabilities", None)
    try:
        capabilities = get_capabilities() if get_capabilities is not None else {}
    except RuntimeError:
        capabilities = {}
    return "avx512_bf16" if capabilities.get("avx512_bf16", False) else "none"


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``, else :mod:`platform`'s)."""
    try:
        with open("/proc/cpuinfo") as cpuinfo:
            for line in cpuinfo:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    import platform

    return platform.processor() or platform.machine() or "unknown CPU"


def machine_line(device: torch.device | str = "cpu") -> str:
    """One line naming the hardware a figure came from: the CPU model, its bf16 support
    (:func:`cpu_bf16_support`), the cores this process may use, torch's threads and, for a
    CUDA ``device``, the GPU. Benchmarks print it beside every ratio; runs log it.

    Example:
        >>> machine_line().startswith("machine: ")
        True
    """
    import os

    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    line = (
        f"machine: {cpu_model()}, {BF16_SUPPORT[cpu_bf16_support()]}, {cores} cores available, "
        f"torch {torch.__version__}, torch threads: {torch.get_num_threads()}"
    )
    device = torch.device(device)
    if device.type == "cuda" and torch.cuda.is_available():
        line += f", GPU {torch.cuda.get_device_name(device)}"
    return line


def cuda_has_bf16(device: torch.device) -> bool:
    """Whether CUDA ``device`` runs bfloat16 natively (Ampere and later).

    Example:
        >>> cuda_has_bf16(torch.device("cpu"))
        False
    """
    if device.type != "cuda" or not torch.cuda.is_available():
        return False
    with torch.cuda.device(device):
        return torch.cuda.is_bf16_supported(including_emulation=False)


def bf16_capable(device: torch.device | str) -> bool:
    """Whether ``device`` has bfloat16 instructions that can make autocast faster than float32:
    a CPU with AMX or AVX-512 bf16 (:func:`cpu_bf16_support`), a CUDA GPU with native bfloat16
    (:func:`cuda_has_bf16`). Elsewhere bfloat16 is emulated and ``precision=auto`` does not time it.

    Example:
        >>> bf16_capable("meta")
        False
    """
    device = torch.device(device)
    if device.type == "cpu":
        return cpu_bf16_support() != "none"
    return device.type == "cuda" and cuda_has_bf16(device)


def time_precisions(network: nn.Module, example: torch.Tensor, min_seconds: float = 0.05) -> dict[str, float]:
    """Seconds per forward and backward of ``network`` on ``example``, in float32 and under bfloat16 autocast.

    Timed as :func:`time_calls` times them. The gradients are cleared afterwards; the
    parameters are untouched.

    Args:
        network: a float32 network (not an :class:`Autocast`), on the device to time.
        example: an input batch for it, on the same device.
        min_seconds: the least time spent timing each precision.

    Returns:
        ``{"float32": seconds, "bfloat16": seconds}``.

    Example:
        >>> timings = time_precisions(nn.Linear(8, 8), torch.zeros(16, 8), min_seconds=0.0)
        >>> sorted(timings), all(t > 0 for t in timings.values())
        (['bfloat16', 'float32'], True)
    """
    runs = {"float32": network, "bfloat16": Autocast(network, torch.bfloat16)}
    calls = {name: (lambda run=run: run(example).float().sum().backward()) for name, run in runs.items()}
    timings = time_calls(calls, example.device, min_seconds)
    network.zero_grad(set_to_none=True)
    return timings


def time_threads(network: nn.Module, example: torch.Tensor, counts, min_seconds: float = 0.05) -> dict[int, float]:
    """Seconds per forward and backward of ``network`` on ``example`` with each number of torch CPU threads in ``counts``.

    Timed as :func:`time_calls` times them, ``torch.set_num_threads`` set before each call, but
    the mean call counts rather than the fastest: where another process (or another virtual
    machine) holds a core now and then, a call with a thread there waits for it, ~10 ms for a
    0.5 ms call on a shared 2-core VM, and a run would pay those waits. Torch's thread count is
    restored afterwards, and the gradients are cleared.

    Args:
        network: the network, on the CPU.
        example: an input batch for it.
        counts: the thread counts to time (each >= 1).
        min_seconds: the least time spent timing each count.

    Returns:
        ``{count: seconds}``.

    Example:
        >>> timings = time_threads(nn.Linear(8, 8), torch.zeros(16, 8), (1, 2), min_seconds=0.0)
        >>> sorted(timings), all(t > 0 for t in timings.values())
        ([1, 2], True)
    """
    before = torch.get_num_threads()

    def call(count: int) -> None:
        torch.set_num_threads(count)
        network(example).sum().backward()

    try:
        calls = {count: (lambda count=count: call(count)) for count in counts}
        return time_calls(calls, example.device, min_seconds, statistic="mean")
    finally:
        torch.set_num_threads(before)
        network.zero_grad(set_to_none=True)


def time_calls(calls: dict, device: torch.device, min_seconds: float = 0.05, statistic: str = "min") -> dict:
    """Seconds per call of each function of ``calls``, timed in turns: two untimed calls each
    first (for the kernels' set-up), then at least three timed ones each, until each has run
    ``min_seconds``. By default the fastest call of each counts, the figure that other load on
    the machine inflates least; ``statistic="mean"`` counts the mean. CUDA work is synchronised
    around each call.

    Args:
        calls: ``{name: function of no arguments}``.
        device: where the calls compute.
        min_seconds: the least time spent timing each function.
        statistic: ``"min"`` or ``"mean"`` of the timed calls.

    Returns:
        ``{name: seconds}``.

    Example:
        >>> timings = time_calls({"sum": lambda: torch.ones(8).sum()}, torch.device("cpu"), 0.0)
        >>> timings["sum"] > 0
        True
    """
    if statistic not in ("min", "mean"):
        raise ValueError(f"statistic must be 'min' or 'mean', got {statistic!r}")
    device = torch.device(device)
    best = dict.fromkeys(calls, float("inf"))
    spent = dict.fromkeys(calls, 0.0)
    rounds = 0
    while rounds < 5 or min(spent.values()) < min_seconds:
        for name, call in calls.items():
            if device.type == "cuda":
                torch.cuda.synchronize(device)
            start = time.perf_counter()
            call()
            if device.type == "cuda":
                torch.cuda.synchronize(device)
            seconds = time.perf_counter() - start
            if rounds >= 2:  # the first calls set kernels up
                best[name] = min(best[name], seconds)
                spent[name] += seconds
        rounds += 1
    if statistic == "mean":
        return {name: spent[name] / (rounds - 2) for name in calls}
    return best


def fastest_threads(timings: dict[int, float], margin: float = THREADS_MARGIN) -> int:
    """The thread count of :func:`time_threads`' ``timings`` to use: the fewest threads, unless
    more time at least ``margin`` times faster (threads the network does not need are left to
    the envs and to other jobs).

    Example:
        >>> fastest_threads({1: 2.0e-3, 2: 1.2e-3})
        2
        >>> fastest_threads({1: 2.0e-3, 2: 1.7e-3})
        1
    """
    choice = min(timings)
    for count in sorted(timings):
        if timings[choice] >= margin * timings[count]:
            choice = count
    return choice


def fastest_precision(timings: dict[str, float], margin: float = AUTO_MARGIN) -> torch.dtype:
    """``torch.bfloat16`` when :func:`time_precisions`' ``timings`` have it at least ``margin``
    times faster than float32, else ``torch.float32`` (a bare tie is not worth bfloat16's rounding).

    Example:
        >>> fastest_precision({"float32": 2.0e-3, "bfloat16": 1.0e-3})
        torch.bfloat16
        >>> fastest_precision({"float32": 2.0e-3, "bfloat16": 1.9e-3})
        torch.float32
    """
    return torch.bfloat16 if timings["float32"] >= margin * timings["bfloat16"] else torch.float32


def resolve_precision(
    name: str, device: torch.device | str, network: nn.Module | None = None, example: torch.Tensor | None = None
) -> torch.dtype:
    """The dtype the networks compute in for ``precision=name`` on ``device``.

    * ``"float32"``: ``torch.float32`` (no autocast);
    * ``"bfloat16"``: ``torch.bfloat16`` on any device (on a CPU without bf16 instructions it
      works, slowly);
    * ``"auto"``: on a :func:`bf16_capable` device, :func:`fastest_precision` of
      :func:`time_precisions` of ``network`` on ``example`` (both needed there); elsewhere
      ``torch.float32``.

    Raises:
        ValueError: naming ``precision`` and the allowed values for anything else, or
            ``network`` when ``auto`` has nothing to time.

    Example:
        >>> resolve_precision("bfloat16", "cpu")
        torch.bfloat16
        >>> resolve_precision("auto", "meta")
        torch.float32
    """
    if name == "auto":
        if not bf16_capable(device):
            return torch.float32
        if network is None or example is None:
            raise ValueError("precision = 'auto': times the network on this bf16-capable device: pass network and example")
        return fastest_precision(time_precisions(network, example))
    if isinstance(name, str) and name in _DTYPES:
        return _DTYPES[name]
    raise ValueError(f"precision = {name!r}: must be one of {', '.join(PRECISIONS)}")


def is_autocast(dtype: torch.dtype | None) -> bool:
    """Whether networks built with ``precision=dtype`` get an :class:`Autocast` wrapper
    (``None`` and ``torch.float32``: no).

    Example:
        >>> is_autocast(None), is_autocast(torch.float32), is_autocast(torch.bfloat16)
        (False, False, True)
    """
    return dtype is not None and dtype != torch.float32


def autocast(module: nn.Module, dtype: torch.dtype | None, device_type: str | None = None) -> nn.Module:
    """``module`` wrapped in :class:`Autocast` for a low-precision ``dtype``, else ``module`` itself.

    Example:
        >>> autocast(nn.Linear(2, 2), torch.bfloat16).dtype
        torch.bfloat16
    """
    return Autocast(module, dtype, device_type) if dtype is not None and is_autocast(dtype) else module


class Autocast(nn.Module):
    """Runs ``module`` under ``torch.autocast(device_type, dtype)``; its low-precision outputs come back as float32.

    The parameters are ``module``'s (float32, untouched); autocast casts them per op, and
    autograd runs the backward of those ops in ``dtype`` too. ``device_type`` ``None``
    (the default) takes the device of the first tensor input at each call, so the wrapper
    follows ``.to(device)``. Outputs (a tensor, or a tuple / list of them) of ``dtype``
    are cast to float32; others (float32 results of autocast's float32 ops, integers) are
    returned as they are.

    Checkpoints: the wrapper is one more module level, so a state dict's keys read
    ``....module.<the network's keys>``; a checkpoint loads into a model built with the
    same precision (float32 vs. bfloat16 changes the keys).

    Example:
        >>> net = Autocast(nn.Sequential(nn.Linear(4, 8), nn.ReLU(), nn.Linear(8, 1)), torch.bfloat16)
        >>> out = net(torch.randn(5, 4))
        >>> out.dtype
        torch.float32
        >>> out.sum().backward()
        >>> net.module[0].weight.grad.dtype
        torch.float32
    """

    def __init__(self, module: nn.Module, dtype: torch.dtype = torch.bfloat16, device_type: str | None = None):
        super().__init__()
        if not isinstance(dtype, torch.dtype) or not dtype.is_floating_point or dtype == torch.float32:
            raise ValueError(f"Autocast needs a low-precision floating dtype (torch.bfloat16, torch.float16), got {dtype}")
        self.module = module
        self.dtype = dtype
        self.device_type = device_type

    def forward(self, *args, **kwargs):
        device_type = self.device_type or _device_type(args, kwargs)
        module = self.module
        if not torch.is_grad_enabled() and not any(isinstance(a, torch.Tensor) and a.requires_grad for a in args):
            module = self._low_precision_copy()
        with torch.autocast(device_type, dtype=self.dtype):
            out = module(*args, **kwargs)
        return self._to_float32(out)

    def _low_precision_copy(self) -> nn.Module:
        """Without autograd (a collector's or an estimator's calls), a copy of the network with
        its weights already in ``dtype``, so autocast has no weight to cast. The copy is refreshed
        from the float32 weights when any of them changed as autograd's version counters see it
        (an optimizer step, ``load_state_dict``, parameters swapped in), so it computes what
        autocast on the network computes; a write through ``.data`` bumps no version and is not
        seen. Networks with buffers (batch norm statistics), and weights that do not require grad
        (target networks, which TorchRL's target updaters move through ``.data``), run as they are."""
        module = self.module
        params = list(module.parameters())
        if not params or next(module.buffers(), None) is not None or not all(p.requires_grad for p in params):
            return module
        key = tuple((id(p), p._version) for p in params)
        copy = self.__dict__.get("_copy")
        if copy is None or self.__dict__["_copy_device"] != params[0].device:
            try:
                copy = copy_module(module, self.dtype)
            except RuntimeError:  # parameters that cannot be deep-copied (non-leaf): no copy
                return module
            self.__dict__.update(_copy=copy, _copy_device=params[0].device, _copy_key=key)
        elif self.__dict__["_copy_key"] != key:
            with torch.no_grad():
                for low, param in zip(copy.parameters(), params, strict=True):
                    low.copy_(param)
            self.__dict__["_copy_key"] = key
        if copy.training != module.training:
            copy.train(module.training)
        return copy

    def _to_float32(self, out):
        if isinstance(out, torch.Tensor):
            return out.float() if out.dtype == self.dtype else out
        if isinstance(out, (tuple, list)):
            return type(out)(self._to_float32(o) for o in out)
        return out

    def extra_repr(self) -> str:
        return f"dtype={self.dtype}" + (f", device_type={self.device_type!r}" if self.device_type else "")


def copy_module(module: nn.Module, dtype: torch.dtype) -> nn.Module:
    """A frozen copy of ``module`` with its parameters in ``dtype`` (no hooks kept out of it)."""
    import copy

    low = copy.deepcopy(module)
    for param in low.parameters():
        param.requires_grad_(False)
        param.data = param.data.to(dtype)
    return low


def _device_type(args, kwargs) -> str:
    for value in (*args, *kwargs.values()):
        if isinstance(value, torch.Tensor):
            return value.device.type
    return "cpu"
