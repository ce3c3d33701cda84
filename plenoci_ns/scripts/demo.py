"""`make demo`: the smallest end-to-end run that exists today.

Builds a synthetic Gaussian scene in code (a uniform plane floating over a textured plane, plus a glossy SH
patch), renders one view with plenoptic derivatives, computes PlenoCI and writes what a user can open:
``rgb.png``, ``lambda0.png`` .. ``lambda2.png`` (eigenvalue heat maps), ``plenoci_mask.png``, ``overlay.png``
and ``summary.json`` into ``--output`` (default ``outputs/demo``). Runs on CPU in well under a minute.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import tyro

from ..plenoptic import default_config, plenoci
from ..render import Camera, Gaussians

C0 = 0.2820947917738781


def _plane(size, n, rgb_fn, z, center=(0.0, 0.0), rest=None):
    h = size / n
    t = (torch.arange(n) + 0.5) * h - size / 2
    X, Y = torch.meshgrid(t + center[0], t + center[1], indexing="ij")
    X, Y = X.reshape(-1), Y.reshape(-1)
    N = X.numel()
    means = torch.stack([X, Y, torch.full_like(X, z)], -1)
    rgb = rgb_fn(X, Y)
    K = 0 if rest is None else rest.shape[0]
    return Gaussians(means, torch.tensor([1.0, 0, 0, 0]).expand(N, 4).clone(),
                     torch.log(torch.tensor([0.7 * h, 0.7 * h, 1e-3])).expand(N, 3).clone(),
                     torch.full((N, 1), 6.0), (rgb - 0.5) / C0,
                     torch.zeros(N, 0, 3) if rest is None else rest.expand(N, K, 3).clone())


def demo_scene() -> Gaussians:
    def checker(x, y):
        k = ((torch.floor(x * 3) + torch.floor(y * 3)) % 2)[:, None]
        return torch.tensor([0.15, 0.2, 0.25]) * (1 - k) + torch.tensor([0.9, 0.85, 0.7]) * k

    g = torch.Generator().manual_seed(3)
    rest = torch.randn(15, 3, generator=g) * 1.2
    parts = [
        _plane(3.0, 90, checker, 0.0),
        _plane(0.9, 30, lambda x, y: torch.tensor([0.8, 0.3, 0.2]).expand(x.shape[0], 3), 0.7),
        _plane(0.6, 20, lambda x, y: torch.tensor([0.4, 0.4, 0.45]).expand(x.shape[0], 3), 0.02, (-0.9, 0.8), rest),
    ]
    K = 15

    def pad(r):
        return torch.cat([r, r.new_zeros(r.shape[0], K - r.shape[1], 3)], 1)

    return Gaussians(*(torch.cat(v) for v in zip(*[(p.means, p.quats, p.scales, p.opacities, p.features_dc,
                                                       pad(p.features_rest)) for p in parts])))


@dataclass
class DemoConfig:
    """Render a synthetic scene with plenoptic derivatives and write its PlenoCI maps."""

    output: Path = Path("outputs/demo")
    """Folder to write (refused if it exists, unless --overwrite)."""
    overwrite: bool = False
    """Replace an existing output folder."""
    width: int = 160
    """Image width in pixels."""
    height: int = 120
    """Image height in pixels."""
    backend: str = "auto"
    """Renderer: auto (CUDA kernel when available), torch or cuda."""


def _heat(x: np.ndarray) -> np.ndarray:
    import cv2

    v = np.log1p(np.maximum(x, 0))
    v = (255 * v / max(v.max(), 1e-12)).astype(np.uint8)
    return cv2.applyColorMap(v, cv2.COLORMAP_INFERNO)


def main(cfg: DemoConfig) -> Path:
    import cv2

    if cfg.output.exists() and not cfg.overwrite:
        raise SystemExit(f"{cfg.output} exists; pass --overwrite to replace it (nothing was written).")
    t0 = time.time()
    device = "cuda" if (cfg.backend != "torch" and torch.cuda.is_available()) else "cpu"
    g = demo_scene().to(device)
    cam = Camera.look_at((0.4, -1.6, 2.4), (0.0, 0.0, 0.0), width=cfg.width, height=cfg.height, fov_deg=45.0,
                         device=device)
    pcfg = dataclasses.replace(default_config(), backend=cfg.backend)
    out = plenoci(g, cam, pcfg)
    tmp = Path(tempfile.mkdtemp(prefix=".demo-", dir=cfg.output.parent if cfg.output.parent.exists() else None))
    rgb = (out["rgb"].clamp(0, 1).cpu().numpy() * 255).round().astype(np.uint8)[..., ::-1]
    cv2.imwrite(str(tmp / "rgb.png"), rgb)
    ev = out["eigenvalues"].cpu().numpy()
    for i in range(3):
        cv2.imwrite(str(tmp / f"lambda{i}.png"), _heat(ev[..., i]))
    mask = out["mask"].cpu().numpy()
    cv2.imwrite(str(tmp / "plenoci_mask.png"), (mask * 255).astype(np.uint8))
    ov = rgb.copy()
    ov[mask] = (0, 255, 255)
    cv2.imwrite(str(tmp / "overlay.png"), ov)
    summary = {"gaussians": len(g), "image": [cfg.width, cfg.height], "device": device,
               "backend": pcfg.backend, "plenoci_pixels": int(mask.sum()), "edge_pixels": int(out["edges"].sum()),
               "median_depth": float(out["median_depth"]), "config": pcfg.to_dict(), "seconds": time.time() - t0}
    (tmp / "summary.json").write_text(json.dumps(summary, indent=2))
    cfg.output.parent.mkdir(parents=True, exist_ok=True)
    if cfg.output.exists():
        shutil.rmtree(cfg.output)
    tmp.rename(cfg.output)
    print(f"wrote {cfg.output}/ (rgb.png, lambda0-2.png, plenoci_mask.png, overlay.png, summary.json): "
          f"{summary['plenoci_pixels']} PlenoCI pixels of {summary['edge_pixels']} edge pixels, "
          f"{summary['seconds']:.1f} s on {device}")
    return cfg.output


def entrypoint() -> None:
    main(tyro.cli(DemoConfig))


if __name__ == "__main__":
    entrypoint()
