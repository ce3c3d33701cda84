"""plenoci-ns: plenoptic change detection and classification between two 3DGS captures (a nerfstudio plugin)."""

import os as _os
import sys as _sys

__version__ = "0.1.0"

# OpenMP wait policy of torch's threads and of the compiled CPU renderer (both use libgomp, which reads
# OMP_WAIT_POLICY once, when torch is first imported). libgomp's default spins at every barrier; on a machine with
# other busy processes the spinning threads steal the cores the working ones need (BENCHMARKS.md, "OpenMP wait
# policy": a 128x96 train step on 2 cores, two processes at once, 149-337 ms spinning vs 56-72 ms passive; idle, the
# same within noise). PASSIVE is set here unless the user chose a policy; it takes effect only when plenoci_ns is
# imported before torch (every ns-plenoci-* command). `ns-train` imports torch first: the CPU renderer then says how
# to set it (plenoci_ns.render.cpu.wait_policy_note).
if "OMP_WAIT_POLICY" in _os.environ:
    OMP_WAIT_POLICY = _os.environ["OMP_WAIT_POLICY"].upper()  # the user's choice
elif "torch" in _sys.modules:
    OMP_WAIT_POLICY = "default (active spinning: torch was imported before plenoci_ns)"
else:
    _os.environ["OMP_WAIT_POLICY"] = "PASSIVE"
    OMP_WAIT_POLICY = "PASSIVE"
