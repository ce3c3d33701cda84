"""Change detection and classification between two plenoci-splat models (paper sec. 4).

``diff(before, after, output, **options)`` is the Python API of ``ns-plenoci-diff`` (same validation, outputs and
report); ``diff_models`` is the in-memory core on two :class:`plenoci_ns.render.Gaussians` (evidence, gating,
masks), in :mod:`plenoci_ns.change.detect`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from .detect import DiffResult, diff_models, load_threshold_preset


def diff(before: str | Path, after: str | Path, output: str | Path, **options: Any) -> Path:
    """Run ``ns-plenoci-diff`` from Python: ``before`` / ``after`` are the runs' config.yml (or run folders),
    ``output`` the folder to write; ``options`` are the other fields of
    :class:`plenoci_ns.change.run.DiffCommandConfig` (e.g. ``overwrite=True``, ``device="cuda"``,
    ``n_sample_views=20``, ``features=FeatureConfig(backend="fallback")``, ``method="pairwise2d"``).
    Returns the output folder."""
    from .run import DiffCommandConfig, run_diff  # lazy: the CLI stack (rich, yaml, grid search) only when called

    return run_diff(DiffCommandConfig(before=Path(before), after=Path(after), output=Path(output), **options))


__all__ = ["diff", "diff_models", "DiffResult", "load_threshold_preset"]
