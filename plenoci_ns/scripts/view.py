"""``ns-plenoci-view <diff output>``: the nerfstudio viewer on a diff result.

Opens the *after* model in nerfstudio's viewer (viser) and adds selectable outputs (the viewer's "Output type"):

- ``change``: colour-coded change classes rendered from both models' per-Gaussian channels
  (max(M_0, M_1), as the masks: red = geometric, blue = appearance, black = unchanged);
- ``change_overlay``: the after render with the change colours blended in;
- ``before_rgb``: the before model rendered from the same viewpoint (so removed objects are visible too).

    ns-plenoci-view diffs/mypair            # the folder ns-plenoci-diff wrote (reads report.json, change_channels.pt)

Uses the checkpoint paths recorded in report.json; loads nerfstudio 1.1.5 checkpoints on torch >= 2.6 (see
``ns-plenoci-viewer``). The extra outputs are rendered with plenoci_ns.render (CUDA kernel on GPU, reference on CPU).
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path

import torch
import tyro

COLORS = torch.tensor([[0.9, 0.15, 0.15], [0.15, 0.45, 0.95]])  # geometric, appearance


@dataclass
class ViewConfig:
    """Open an ns-plenoci-diff result in the nerfstudio viewer."""

    diff_dir: tyro.conf.Positional[Path]
    """Output folder of ns-plenoci-diff."""
    websocket_port: int = 7007
    """Viewer port."""


def change_outputs(g0, c0, g1, c1, camera, rgb_after):
    """Extra viewer outputs for one nerfstudio camera (tensors [H,W,3])."""
    from plenoci_ns.render import Camera, render

    cam = Camera.from_nerfstudio(camera.to("cpu"), 0).to(device=g1.device)
    m0 = render(g0, cam, features=c0)
    m1 = render(g1, cam, features=c1)
    soft = torch.maximum(m0["features"], m1["features"])  # [H,W,3] = (changed, geometric, appearance)
    col = soft[..., 1:2] * COLORS[0].to(soft) + soft[..., 2:3] * COLORS[1].to(soft)
    col = col * (soft[..., :1] >= 0.5)
    over = torch.where(soft[..., :1] >= 0.5, 0.45 * rgb_after + 0.55 * col, rgb_after)
    return {"change": col.clamp(0, 1), "change_overlay": over.clamp(0, 1), "before_rgb": m0["rgb"].clamp(0, 1)}


def main(cfg: ViewConfig) -> None:
    d = Path(cfg.diff_dir)
    rep_path, ch_path = d / "report.json", d / "change_channels.pt"
    for p in (rep_path, ch_path):
        if not p.exists():
            raise SystemExit(f"ns-plenoci-view: {p} not found: pass a folder written by ns-plenoci-diff "
                             "(method plenoci).")
    rep = json.loads(rep_path.read_text())
    from nerfstudio.scripts.viewer.run_viewer import _start_viewer
    from nerfstudio.utils.eval_utils import eval_setup

    from plenoci_ns.render import Gaussians

    from .viewer import allow_nerfstudio_checkpoints

    with allow_nerfstudio_checkpoints():
        config, pipeline, _, step = eval_setup(Path(rep["after"]), test_mode="test")
    config.vis = "viewer"  # as ns-viewer does: the run may have trained with another --vis
    config.viewer.websocket_port = cfg.websocket_port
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


def entrypoint() -> None:
    try:
        main(tyro.cli(ViewConfig))
    except SystemExit:
        raise
    except Exception as e:  # noqa: BLE001
        print(f"ns-plenoci-view: error: {type(e).__name__}: {e}", file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    entrypoint()
