"""The device a run trains on.

Example:
    >>> resolve_device("cpu")
    device(type='cpu')
"""

from __future__ import annotations

import torch

__all__ = ["resolve_device"]


def resolve_device(name: str) -> torch.device:
    """Returns the device of a ``device=`` value.

    Args:
        name: ``"auto"`` (CUDA when present, else the CPU) or anything ``torch.device`` takes.

    Returns:
        The device.

    Example:
        >>> resolve_device("auto").type in ("cpu", "cuda")
        True
    """
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)
