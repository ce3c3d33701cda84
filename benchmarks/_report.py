"""What every benchmark script stamps on its report and how it writes it (shared by the scripts in this folder)."""

from __future__ import annotations

import datetime
import json
import platform
import sys
from pathlib import Path
from typing import Any, Optional, Sequence, Tuple


def stamp(argv: Optional[Sequence[str]], use_cuda: bool) -> Tuple[str, str, str]:
    """(device name, UTC date, the command line that reproduces this run)."""
    import torch

    device = torch.cuda.get_device_name(0) if use_cuda else platform.processor() or "cpu"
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
