"""Where the package's data folders are: ``configs/`` (presets) and ``kernels/`` (CUDA/C++ sources).

In the repository they are top-level folders (``configs/``, ``kernels/``, beside ``plenoci_ns/``); a wheel or a
non-editable install carries them inside the package as ``plenoci_ns/configs`` and ``plenoci_ns/kernels``
(pyproject.toml maps the top-level folders onto those packages). :func:`data_dir` finds whichever exists, so a source
checkout on ``PYTHONPATH``, an editable install and a wheel all work.
"""

from __future__ import annotations

from pathlib import Path

_PKG = Path(__file__).resolve().parent
NAMES = ("configs", "kernels")


def data_dir(name: str) -> Path:
    """The folder ``name`` ("configs" or "kernels"): inside the installed package, else the checkout's top level.
    Returns the installed-package path when neither exists (callers name it in their error)."""
    if name not in NAMES:
        raise ValueError(f"data_dir: {name!r} is not one of {NAMES}")
    for cand in (_PKG / name, _PKG.parent / name):
        if cand.is_dir():
            return cand
    return _PKG / name
