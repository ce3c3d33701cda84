"""What every benchmark script stamps on its report and how it writes it (shared by the scripts in this folder)."""

from __future__ import annotations

import datetime
import json
import os
import platform
import sys
from pathlib import Path
from typing import Any, Optional, Sequence, Tuple


def pin_cpu_kernels() -> Optional[str]:
    """Pin PyTorch's CPU kernels to AVX2 where the processor has it, unless ``ATEN_CPU_CAPABILITY`` is already set.

    PyTorch chooses its CPU kernels' vector width at run time (AVX-512 where present). The rounding differs and,
    through training, so do the models: `make demo` gave mIoU 0.870 with AVX-512 kernels and 0.929 with AVX2 on one
    machine, and calib_09 0.715 against 0.997 (BENCHMARKS.md, "Checks of the twenty-eighth session"). The benchmark
    figures of every session so far came from AVX2 machines, so the scripts pin AVX2 to stay comparable. Must run
    before torch is imported; the spawned jobs inherit it. Returns the value in effect (None: not pinned)."""
    if "ATEN_CPU_CAPABILITY" not in os.environ and platform.machine() in ("x86_64", "AMD64"):
        try:
            flags = Path("/proc/cpuinfo").read_text()
        except OSError:
            flags = ""
        if " avx2" in flags:
            os.environ["ATEN_CPU_CAPABILITY"] = "avx2"
    return os.environ.get("ATEN_CPU_CAPABILITY")


def stamp(argv: Optional[Sequence[str]], use_cuda: bool) -> Tuple[str, str, str]:
    """(device name, UTC date, the command line that reproduces this run). The device names a pinned
    ``ATEN_CPU_CAPABILITY`` (:func:`pin_cpu_kernels`)."""
    import torch

    device = torch.cuda.get_device_name(0) if use_cuda else platform.processor() or "cpu"
    if os.environ.get("ATEN_CPU_CAPABILITY"):
        device += f" (ATEN_CPU_CAPABILITY={os.environ['ATEN_CPU_CAPABILITY']})"
    date = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    cmd = "python " + " ".join([sys.argv[0]] + list(argv if argv is not None else sys.argv[1:]))
    return device, date, cmd


def publish(table: str, report: Optional[Path], md_name: str, json_name: str, payload: Any) -> None:
    """Print the markdown ``table``; with a ``report`` folder also write it and the JSON ``payload`` there."""
    print(table, flush=True)
    if report is not None:
        report.mkdir(parents=True, exist_ok=True)
        (report / md_name).write_text(table + "\n")
        (report / json_name).write_text(json.dumps(payload, indent=2, default=str))
        print(f"written: {report / md_name}, {report / json_name}", flush=True)
