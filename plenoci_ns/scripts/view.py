"""``ns-plenoci-view <diff output>``: the nerfstudio viewer on a diff result.

Opens the *after* model in nerfstudio's viewer (viser) and adds selectable outputs (the viewer's "Output type"):

- ``change``: colour-coded change classes rendered from both models' per-Gaussian channels
  (max(M_0, M_1), as the masks: red = geometric, blue = appearance, black = unchanged);
- ``change_overlay``: the after render with the change colours blended in;
- ``before_rgb``: the before model rendered from the same viewpoint (so removed objects are visible too).

    ns-plenoci-view diffs/mypair            # the folder ns-plenoci-diff wrote (reads report.json, change_channels.pt)
    ns-plenoci-view diffs/mypair --host 0.0.0.0 --port 7010   # reachable from other machines (default: this one)

Works from any folder: report.json records absolute paths, and the run's config.yml is read with its capture and
checkpoint folders resolved (plenoci_ns.splat.runs). Starts without network access (nothing is downloaded).
Uses the checkpoint paths recorded in report.json; loads nerfstudio 1.1.5 checkpoints on torch >= 2.6 (see
``ns-plenoci-viewer``). The extra outputs are rendered with plenoci_ns.render (CUDA kernel on GPU, reference on CPU).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Tuple

import torch
import tyro
from nerfstudio.scripts.viewer.run_viewer import _start_viewer
from nerfstudio.utils.eval_utils import eval_setup

from plenoci_ns.change.overlay import CLASS_RGB
from plenoci_ns.render import Camera, Gaussians, render
from plenoci_ns.scripts._cli import run
from plenoci_ns.scripts.viewer import allow_nerfstudio_checkpoints
from plenoci_ns.splat.runs import anchor_paths

COLORS = torch.tensor([CLASS_RGB[1], CLASS_RGB[2]]) / 255.0  # geometric, appearance (as the overlays)


class ViewInputError(ValueError):
    """A diff folder ns-plenoci-view cannot open; the message names the file and the fix."""


@dataclass
class ViewConfig:
    """Open an ns-plenoci-diff result in the nerfstudio viewer (after model, with change outputs)."""

    diff_dir: tyro.conf.Positional[Path]
    """Output folder of ns-plenoci-diff."""
    host: str = "127.0.0.1"
    """Address the viewer listens on: 127.0.0.1 (this machine only) or 0.0.0.0 (every interface: anyone who can
    reach this machine can see the scene)."""
    port: int = 7007
    """Viewer port (open http://<host>:<port> in a browser)."""


def change_outputs(g0, c0, g1, c1, camera, rgb_after):
    """Extra viewer outputs for one nerfstudio camera (tensors [H,W,3])."""
    cam = Camera.from_nerfstudio(camera.to("cpu"), 0).to(device=g1.device)
    m0 = render(g0, cam, features=c0)
    m1 = render(g1, cam, features=c1)
    soft = torch.maximum(m0["features"], m1["features"])  # [H,W,3] = (changed, geometric, appearance)
    col = soft[..., 1:2] * COLORS[0].to(soft) + soft[..., 2:3] * COLORS[1].to(soft)
    changed = soft[..., :1] >= 0.5
    col = col * changed
    # overlay: the after render with class-coloured stripes bordered black/white (readable on any scene colour;
    # '/' geometric, '\\' appearance, as in overlays/)
    H, W = soft.shape[:2]
    yy, xx = torch.meshgrid(torch.arange(H, device=soft.device), torch.arange(W, device=soft.device), indexing="ij")
    geo = soft[..., 1] >= soft[..., 2]
    phase = torch.where(geo, (xx + yy) % 10, (xx - yy) % 10)[..., None]
    stripe = torch.where(phase == 0, torch.zeros_like(col), torch.where(phase == 2, torch.ones_like(col), col))
    over = torch.where(changed & (phase <= 2), stripe, rgb_after)
    return {"change": col.clamp(0, 1), "change_overlay": over.clamp(0, 1), "before_rgb": m0["rgb"].clamp(0, 1)}


def _paths(d: Path) -> Tuple[dict, Path]:
    rep_path, ch_path = d / "report.json", d / "change_channels.pt"
    for p in (rep_path, ch_path):
        if not p.exists():
            raise ViewInputError(f"{p} not found: pass a folder written by ns-plenoci-diff (method plenoci).")
    try:
        rep = json.loads(rep_path.read_text())
    except json.JSONDecodeError as e:
        raise ViewInputError(f"{rep_path}: not valid JSON ({e}); re-run ns-plenoci-diff") from e

    def here(p: str) -> Path:  # absolute since this version; older reports: relative to where the diff ran
        q = Path(p)
        return q if q.is_absolute() or q.exists() else (d / q)

    rep["after"] = str(here(rep["after"]))
    rep["checkpoints"] = [str(here(c)) for c in rep["checkpoints"]]
    for p in [rep["after"], *rep["checkpoints"]]:
        if not Path(p).exists():
            raise ViewInputError(f"{rep_path} names {p}, which does not exist (moved or deleted?): re-run "
                                 "ns-plenoci-diff on the runs where they are now")
    return rep, ch_path


def main(cfg: ViewConfig) -> None:
    d = Path(cfg.diff_dir).resolve()
    rep, ch_path = _paths(d)
    with allow_nerfstudio_checkpoints():
        config, pipeline, _, step = eval_setup(Path(rep["after"]), test_mode="test",
                                               update_config_callback=lambda c: _anchored(c, Path(rep["after"])))
    config.vis = "viewer"  # as ns-viewer does: the run may have trained with another --vis
    config.viewer.websocket_port = cfg.port
    config.viewer.websocket_host = cfg.host
    dev = pipeline.device
    g0 = Gaussians.from_nerfstudio_checkpoint(Path(rep["checkpoints"][0])).to(dev)
    g1 = Gaussians.from_nerfstudio_checkpoint(Path(rep["checkpoints"][1])).to(dev)
    ch = torch.load(ch_path, map_location="cpu", weights_only=True)
    c0, c1 = ch["before"].to(dev).float(), ch["after"].to(dev).float()
    model = pipeline.model
    base = model.get_outputs

    def get_outputs(camera):
        out = base(camera)
        with torch.no_grad():
            out.update(change_outputs(g0, c0, g1, c1, camera, out["rgb"].detach()))
        return out

    model.get_outputs = get_outputs
    _start_viewer(config, pipeline, step)


def _anchored(config, cfg_path: Path):
    anchor_paths(config, cfg_path.parent)
    return config


def entrypoint() -> None:
    run("ns-plenoci-view", main, tyro.cli(ViewConfig))


if __name__ == "__main__":
    entrypoint()
