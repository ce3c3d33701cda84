"""ns-plenoci-diff: changes between two plenoci-splat checkpoints (masks, classes, report, PLY).

    ns-plenoci-diff --before outputs/before/plenoci-splat/<ts>/config.yml \
                    --after  outputs/after/plenoci-splat/<ts>/config.yml --output diffs/mypair
"""

from __future__ import annotations

import sys

import tyro

from ..change.run import DiffCommandConfig, DiffInputError, run_diff


def entrypoint() -> None:
    cfg = tyro.cli(DiffCommandConfig)
    try:
        run_diff(cfg)
    except DiffInputError as e:
        print(f"ns-plenoci-diff: error: {e}", file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    entrypoint()
