"""A trained run folder (``outputs/<experiment>/plenoci-splat/<timestamp>/``) read from any working directory.

nerfstudio writes ``config.yml`` with the paths as typed on the ``ns-train`` command line: ``data: pair/before`` and
``output_dir: outputs`` are relative to the folder training ran in, so a tool started elsewhere cannot find the
capture or the checkpoints. :func:`load_run_config` reads a run's ``config.yml`` and makes every path absolute:

* the capture (``data``, ``pipeline.datamanager.data`` and the dataparser's): as written if it exists from here,
  else resolved against the folder training ran in (derived from ``output_dir/experiment/method/timestamp``, which
  ends in the run folder), else the absolute capture path that training recorded in ``plenoci_world_frame.json``;
* ``output_dir``, ``experiment_name``, ``timestamp``: set so that ``get_base_dir()`` is the run folder itself (its
  checkpoints are found even after the run folder was moved).

:class:`plenoci_ns.splat.trainer.PlenociTrainerConfig` also writes absolute paths to begin with (new runs).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Dict, Optional, Tuple

import yaml


class RunConfigError(ValueError):
    """A run folder / config.yml that cannot be used; the message names the file and the fix."""


def find_config(path: Path) -> Path:
    """``config.yml`` of a run given as the file itself or its run folder."""
    path = Path(path)
    if not path.exists():
        raise RunConfigError(f"{path}: no such file. Pass the config.yml that `ns-train plenoci-splat` wrote "
                             "(outputs/<experiment>/plenoci-splat/<timestamp>/config.yml) or its folder.")
    if path.is_dir():
        if not (path / "config.yml").is_file():
            raise RunConfigError(f"{path / 'config.yml'}: no config.yml in that folder. Pass the run folder or its "
                                 "config.yml.")
        path = path / "config.yml"
    return path.resolve()


def read_world_frame_record(run_dir: Path) -> Optional[Dict[str, Any]]:
    """``plenoci_world_frame.json`` beside config.yml (written by plenoci-splat training), or None."""
    p = Path(run_dir) / "plenoci_world_frame.json"
    if not p.is_file():
        return None
    try:
        rec = json.loads(p.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise RunConfigError(f"{p}: not valid JSON ({e}); restore it from the training run or delete it") from e
    return rec if isinstance(rec, dict) else None


def training_folder(cfg: Any, run_dir: Path) -> Optional[Path]:
    """The folder ``ns-train`` ran in, when the saved ``output_dir`` is relative and still ends in ``run_dir``."""
    try:
        base = Path(cfg.output_dir) / cfg.experiment_name / cfg.method_name / cfg.timestamp
    except (AttributeError, TypeError):
        return None
    if base.is_absolute():
        return None
    parts = run_dir.parts
    if len(parts) <= len(base.parts) or tuple(parts[-len(base.parts):]) != base.parts:
        return None
    return Path(*parts[: -len(base.parts)])


def resolve_capture(cfg: Any, run_dir: Path, data: Optional[Path]) -> Optional[Path]:
    """Absolute path of a capture path saved in a run's config (see the module docstring), or None if not found."""
    if data is None:
        return None
    data = Path(data)
    cands = [data] if data.is_absolute() else [Path.cwd() / data]
    if not data.is_absolute():
        tf = training_folder(cfg, run_dir)
        if tf is not None:
            cands.append(tf / data)
    rec = read_world_frame_record(run_dir)
    if rec is not None and rec.get("capture"):
        cap = Path(rec["capture"])
        if cap.name == data.name:
            cands.append(cap)
    for c in cands:
        if c.exists():
            return c.resolve()
    return None


def load_run_config(path: Path) -> Tuple[Path, Any]:
    """(absolute config.yml path, TrainerConfig with absolute paths) of a run; raises :class:`RunConfigError`."""
    cfg_path = find_config(path)
    try:
        cfg = yaml.load(cfg_path.read_text(), Loader=yaml.Loader)  # nerfstudio's own format (python objects)
    except Exception as e:  # noqa: BLE001 - any parse/constructor error means the same to the user
        raise RunConfigError(f"{cfg_path}: cannot be read as a nerfstudio config ({type(e).__name__}: "
                             f"{str(e).splitlines()[0] if str(e) else ''}).") from e
    if not hasattr(cfg, "pipeline"):
        raise RunConfigError(f"{cfg_path}: not a nerfstudio run config (no pipeline). Pass the config.yml that "
                             "ns-train wrote.")
    anchor_paths(cfg, cfg_path.parent)
    return cfg_path, cfg


def anchor_paths(cfg: Any, run_dir: Path) -> None:
    """Make the capture paths of ``cfg`` absolute and point ``get_base_dir()`` at ``run_dir`` (in place)."""
    run_dir = Path(run_dir).resolve()
    dm = cfg.pipeline.datamanager
    dp = getattr(dm, "dataparser", None)
    saved = getattr(dm, "data", None) or getattr(dp, "data", None) or getattr(cfg, "data", None)
    if saved is not None and str(saved) not in ("", "."):
        cap = resolve_capture(cfg, run_dir, Path(saved))
        if cap is not None:
            for obj in (cfg, dm, dp):
                if obj is not None and getattr(obj, "data", None) is not None:
                    obj.data = cap
            if dp is not None and getattr(dp, "data", None) is None:
                dp.data = cap
    ref = getattr(dp, "reference_capture", None)
    if ref is not None and not Path(ref).is_absolute():
        r = resolve_capture(cfg, run_dir, Path(ref))
        if r is not None:
            dp.reference_capture = r
    if hasattr(cfg, "output_dir") and run_dir.parent.name == getattr(cfg, "method_name", None):
        cfg.output_dir = run_dir.parents[2]
        cfg.experiment_name = run_dir.parents[1].name
        cfg.timestamp = run_dir.name


def capture_of(cfg: Any, run_dir: Path) -> Optional[Path]:
    """The capture a run was trained on (absolute), from the training record, else from its config."""
    rec = read_world_frame_record(run_dir)
    if rec is not None and rec.get("capture"):
        return Path(rec["capture"])
    dm = cfg.pipeline.datamanager
    data = getattr(dm, "data", None) or getattr(getattr(dm, "dataparser", None), "data", None)
    return None if data is None else Path(data)
