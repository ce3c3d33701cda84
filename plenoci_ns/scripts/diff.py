"""ns-plenoci-diff: changes between two plenoci-splat checkpoints (masks, classes, report, PLY).

    ns-plenoci-diff --before outputs/before/plenoci-splat/<ts>/config.yml \
                    --after  outputs/after/plenoci-splat/<ts>/config.yml --output diffs/mypair
"""

from __future__ import annotations

import tyro

from ..change.run import DiffCommandConfig, run_diff
from ._cli import run


def entrypoint() -> None:
    cfg = tyro.cli(DiffCommandConfig)
    run("ns-plenoci-diff", run_diff, cfg)


if __name__ == "__main__":
    entrypoint()
