"""A 3DGS scene as plain tensors, in nerfstudio's parametrisation.

`Gaussians` holds exactly what splatfacto's ``model.gauss_params`` holds (means, log scales, wxyz quaternions,
logit opacities, SH DC and rest coefficients), plus optional per-Gaussian feature vectors and instance ids
(plenoci-splat). Every renderer in `plenoci_ns.render` takes this one type.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any, Dict, Mapping, Optional

import torch
from torch import Tensor

# Keys under ckpt["pipeline"] that nerfstudio 1.1.5 splatfacto writes (dependencies.md).
_GAUSS_KEYS = ("means", "scales", "quats", "features_dc", "features_rest", "opacities")
_PREFIX = "_model.gauss_params."
# Written by plenoci-splat (plenoci_ns.splat); optional for stock splatfacto checkpoints.
INSTANCE_FEATURES_KEY = _PREFIX + "instance_features"
INSTANCE_IDS_KEY = "_model.instance_ids"


class CheckpointError(ValueError):
    """A checkpoint that cannot be used; the message names the file and what to do."""


@dataclass
class Gaussians:
    """N Gaussians in world space (nerfstudio / gsplat conventions).

    Attributes:
        means: [N, 3] centres.
        quats: [N, 4] rotations as (w, x, y, z); need not be normalised (normalised on use).
        scales: [N, 3] log scales (the Gaussian's standard deviations are ``exp(scales)``).
        opacities: [N, 1] or [N] opacity logits (opacity = sigmoid).
        features_dc: [N, 3] SH degree-0 coefficients (colour = SH(v) + 0.5, clamped at 0, as splatfacto).
        features_rest: [N, K, 3] higher SH coefficients, K in {0, 3, 8, 15} (degree 0..3).
        features: optional [N, F] extra per-Gaussian channels (e.g. instance features) rendered on request.
        instance_ids: optional [N] int64 instance id per Gaussian (-1 = none).
        scale_eps: the supplementary's epsilon the scene was trained with (``S_ii = s_i + eps``); renderers use it
            unless told otherwise. 0 for stock splatfacto.
    """

    means: Tensor
    quats: Tensor
    scales: Tensor
    opacities: Tensor
    features_dc: Tensor
    features_rest: Tensor
    features: Optional[Tensor] = None
    instance_ids: Optional[Tensor] = None
    scale_eps: float = 0.0

    def __post_init__(self) -> None:
        n = self.means.shape[0]
        if self.means.shape != (n, 3):
            raise ValueError(f"means must be [N,3], got {tuple(self.means.shape)}")
        if self.quats.shape != (n, 4):
            raise ValueError(f"quats must be [N,4] (wxyz), got {tuple(self.quats.shape)}")
        if self.scales.shape != (n, 3):
            raise ValueError(f"scales must be [N,3] (log), got {tuple(self.scales.shape)}")
        if self.opacities.shape not in ((n,), (n, 1)):
            raise ValueError(f"opacities must be [N] or [N,1] (logit), got {tuple(self.opacities.shape)}")
        if self.features_dc.shape != (n, 3):
            raise ValueError(f"features_dc must be [N,3], got {tuple(self.features_dc.shape)}")
        if self.features_rest.dim() != 3 or self.features_rest.shape[0] != n or self.features_rest.shape[2] != 3:
            raise ValueError(f"features_rest must be [N,K,3], got {tuple(self.features_rest.shape)}")
        if self.features_rest.shape[1] not in (0, 3, 8, 15):
            raise ValueError(f"features_rest must have K in (0,3,8,15), got K={self.features_rest.shape[1]}")
        if self.features is not None and (self.features.dim() != 2 or self.features.shape[0] != n):
            raise ValueError(f"features must be [N,F], got {tuple(self.features.shape)}")
        if self.instance_ids is not None and self.instance_ids.shape != (n,):
            raise ValueError(f"instance_ids must be [N], got {tuple(self.instance_ids.shape)}")

    # ------------------------------------------------------------------ basic properties
    def __len__(self) -> int:
        return self.means.shape[0]

    @property
    def device(self) -> torch.device:
        return self.means.device

    @property
    def dtype(self) -> torch.dtype:
        return self.means.dtype

    @property
    def sh_degree(self) -> int:
        """Highest SH degree the coefficients allow."""
        return int(math.isqrt(self.features_rest.shape[1] + 1)) - 1

    def to(self, device=None, dtype=None) -> "Gaussians":
        """Copy to a device / floating dtype (instance ids stay int64)."""
        out = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if not isinstance(v, Tensor):
                out[f.name] = v
            elif v.is_floating_point():
                out[f.name] = v.to(device=device, dtype=dtype)
            else:
                out[f.name] = v.to(device=device)
        return Gaussians(**out)

    def _map(self, fn) -> "Gaussians":
        return Gaussians(**{f.name: (fn(v) if isinstance(v, Tensor) else v)
                            for f in fields(self) for v in [getattr(self, f.name)]})

    def detach(self) -> "Gaussians":
        return self._map(lambda v: v.detach())

    def index(self, idx: Tensor) -> "Gaussians":
        """A subset (boolean mask or index tensor)."""
        return self._map(lambda v: v[idx])

    def with_features(self, features: Optional[Tensor]) -> "Gaussians":
        return replace(self, features=features)

    # ------------------------------------------------------------------ activations
    def opacity(self) -> Tensor:
        """[N] opacity in (0, 1)."""
        return torch.sigmoid(self.opacities.reshape(-1))

    def scale(self, eps: float = 0.0) -> Tensor:
        """[N,3] standard deviations plus the supplementary's epsilon (``S_ii = s_i + eps``, eq. S-last)."""
        return torch.exp(self.scales) + eps

    def shs(self) -> Tensor:
        """[N, K+1, 3] all SH coefficients, DC first (nerfstudio's ``get_colors`` layout)."""
        return torch.cat([self.features_dc[:, None, :], self.features_rest], dim=1)

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_gauss_params(cls, params: Mapping[str, Tensor], *, features: Optional[Tensor] = None,
                          instance_ids: Optional[Tensor] = None) -> "Gaussians":
        """From splatfacto's ``model.gauss_params`` (keeps autograd). Reads ``instance_features`` if present."""
        missing = [k for k in _GAUSS_KEYS if k not in params]
        if missing:
            raise KeyError(f"gauss_params lacks {missing}; expected the splatfacto keys {list(_GAUSS_KEYS)}")
        if features is None and "instance_features" in params:
            features = params["instance_features"]
        return cls(means=params["means"], quats=params["quats"], scales=params["scales"],
                   opacities=params["opacities"], features_dc=params["features_dc"],
                   features_rest=params["features_rest"], features=features, instance_ids=instance_ids)

    @classmethod
    def from_nerfstudio_checkpoint(cls, path: str | Path, map_location: str | torch.device = "cpu") -> "Gaussians":
        """Load a splatfacto / plenoci-splat checkpoint (``.../nerfstudio_models/step-*.ckpt``).

        ``path`` may be the ``.ckpt`` file, its ``nerfstudio_models`` folder (the newest step is taken) or the
        run folder holding ``config.yml``. Instance features (``_model.gauss_params.instance_features``) and ids
        (``_model.instance_ids``) are read when present (plenoci-splat writes them).
        """
        ckpt_path = resolve_checkpoint(path)
        ckpt = load_checkpoint_dict(ckpt_path, map_location=map_location)
        state = ckpt["pipeline"]
        missing = [k for k in _GAUSS_KEYS if _PREFIX + k not in state]
        if missing:
            raise CheckpointError(
                f"{ckpt_path}: not a Gaussian-splatting checkpoint (no {', '.join(_PREFIX + k for k in missing)}). "
                "Train it with `ns-train plenoci-splat` (or splatfacto).")
        p = {k: state[_PREFIX + k].float() for k in _GAUSS_KEYS}
        n = p["means"].shape[0]
        for k, v in p.items():
            if v.shape[0] != n:
                raise CheckpointError(f"{ckpt_path}: {_PREFIX + k} has {v.shape[0]} rows, means has {n}: corrupted?")
            if not torch.isfinite(v).all():
                raise CheckpointError(f"{ckpt_path}: {_PREFIX + k} holds NaN/inf values: corrupted checkpoint.")
        feats = state.get(INSTANCE_FEATURES_KEY)
        ids = state.get(INSTANCE_IDS_KEY)
        meta = ckpt.get("plenoci") or {}
        return cls(**p, features=None if feats is None else feats.float(),
                   instance_ids=None if ids is None else ids.long(), scale_eps=float(meta.get("scale_eps", 0.0)))


def resolve_checkpoint(path: str | Path) -> Path:
    """Find the ``.ckpt`` file for a checkpoint file, a ``nerfstudio_models`` folder, a run folder or config.yml."""
    p = Path(path)
    if not p.exists():
        raise CheckpointError(f"{p}: no such file or folder. Pass a step-*.ckpt, its run folder or its config.yml.")
    if p.is_file() and p.name.endswith(".yml"):
        p = p.parent
    if p.is_dir():
        d = p / "nerfstudio_models" if (p / "nerfstudio_models").is_dir() else p
        ckpts = sorted(d.glob("step-*.ckpt"), key=lambda q: int(q.stem.split("-")[-1]))
        if not ckpts:
            raise CheckpointError(f"{d}: no step-*.ckpt inside. Has training written a checkpoint yet?")
        p = ckpts[-1]
    return p


def load_checkpoint_dict(path: Path, map_location: Any = "cpu") -> Dict[str, Any]:
    """torch.load a nerfstudio checkpoint (weights_only=False: nerfstudio 1.1.5 pickles numpy objects), validated."""
    try:
        ckpt = torch.load(path, map_location=map_location, weights_only=False)
    except Exception as e:  # noqa: BLE001 - re-raised with the file name
        raise CheckpointError(f"{path}: cannot be read as a torch checkpoint ({type(e).__name__}: {e}). "
                              "The file is corrupted or truncated: retrain or copy it again.") from e
    if not isinstance(ckpt, dict) or "pipeline" not in ckpt:
        raise CheckpointError(f"{path}: not a nerfstudio checkpoint (no 'pipeline' state).")
    return ckpt
