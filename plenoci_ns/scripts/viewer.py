"""``ns-plenoci-viewer``: nerfstudio's ``ns-viewer`` that can load nerfstudio 1.1.5 checkpoints on torch >= 2.6.

nerfstudio 1.1.5 loads checkpoints with a bare ``torch.load(path)``; since torch 2.6 that means
``weights_only=True``, which refuses the numpy objects nerfstudio pickles (nerfstudio issue 3683). This wrapper sets
``TORCH_FORCE_NO_WEIGHTS_ONLY_LOAD=1`` for its own process only (torch then loads call sites that did not pass
``weights_only``, i.e. nerfstudio's, as before 2.6) and runs the stock viewer with the same arguments:

    ns-plenoci-viewer --load-config outputs/<exp>/plenoci-splat/<timestamp>/config.yml

Stock commands need the variable set by the user:  ``TORCH_FORCE_NO_WEIGHTS_ONLY_LOAD=1 ns-viewer --load-config ...``
(likewise ``ns-render``, ``ns-eval``, ``ns-export``). Only load checkpoints you trust: unpickling runs code.
"""

from __future__ import annotations

import contextlib
import os
import sys

from plenoci_ns.scripts._cli import run

ENV = "TORCH_FORCE_NO_WEIGHTS_ONLY_LOAD"


def register_plenoci_methods() -> None:
    """Make ``plenoci-splat`` known to nerfstudio even where the package's entry point is not installed
    (a source checkout on PYTHONPATH, the GPU machine): nerfstudio's eval_setup looks the method up by name."""
    from nerfstudio.configs import method_configs  # lazy: nerfstudio is imported only by the commands that need it

    if "plenoci-splat" not in method_configs.all_methods:
        from plenoci_ns.splat.config import plenoci_splat  # lazy: only where the entry point is missing

        method_configs.all_methods["plenoci-splat"] = plenoci_splat.config
        method_configs.all_descriptions["plenoci-splat"] = plenoci_splat.description


@contextlib.contextmanager
def allow_nerfstudio_checkpoints():
    """Within the block, torch.load calls that do not pass ``weights_only`` unpickle fully (nerfstudio's), and
    plenoci-splat is registered with nerfstudio."""
    register_plenoci_methods()
    old = os.environ.get(ENV)
    os.environ[ENV] = "1"
    try:
        yield
    finally:
        if old is None:
            os.environ.pop(ENV, None)
        else:
            os.environ[ENV] = old


def entrypoint() -> None:
    """Run nerfstudio's viewer (``ns-viewer``) with checkpoint loading fixed for torch >= 2.6."""
    os.environ[ENV] = "1"
    register_plenoci_methods()
    from nerfstudio.scripts.viewer.run_viewer import entrypoint as ns_viewer  # after ENV is set: read at import

    sys.argv[0] = "ns-plenoci-viewer"
    run("ns-plenoci-viewer", ns_viewer)


if __name__ == "__main__":
    entrypoint()
