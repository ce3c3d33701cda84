"""Device resolution, once for the package: ``"auto"`` means CUDA when available, else CPU."""

from __future__ import annotations

import torch


def resolve_device(name: str | torch.device | None = "auto") -> torch.device:
    """``"auto"`` (or None) -> ``cuda`` when available, else ``cpu``; ``"cpu"``; ``"cuda"`` / ``"cuda:N"``, refused
    with a ValueError saying what to pass instead where CUDA is not available."""
    if isinstance(name, torch.device):
        name = str(name)
    if name in (None, "", "auto"):
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise ValueError(f"device {name!r} but CUDA is not available here; use 'cpu' or 'auto'")
    if not (name == "cpu" or name.startswith("cuda")):
        raise ValueError(f"device must be 'auto', 'cpu' or 'cuda[:N]', got {name!r}")
    return torch.device(name)
