"""plenoci-splat: nerfstudio's splatfacto with 3DGUT rendering, MCMC densification and instance features.

One model, two renderers with the same semantics and the same losses:
- CUDA: gsplat 1.5.3 ``rasterization(..., with_ut=True, with_eval3d=True, packed=False)`` (3DGUT: unscented
  projection, Gaussian response evaluated in 3D along each ray). gsplat accepts only 3 channels per call with
  eval3d, so features and depth go through a second call with ``channel_chunk=3``.
- CPU: ``plenoci_ns.render.render(..., backend="cpu")``, the compiled C++/OpenMP twin of the reference renderer
  (same eval3d semantics, same pairs, a C++ backward pass), or ``backend="torch"``, the pure-PyTorch reference
  differentiated by autograd (``--pipeline.model.renderer reference``; also what ``auto`` falls back to, with the
  build error reported, when the C++ extension cannot be built).

The paper's scale epsilon (supplementary A: ``S_ii = s_i + eps``, eps = 1e-3, in every forward and backward pass)
is applied to the scales handed to either renderer (``scale_eps``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Dict, List, Literal, Optional, Sequence, Tuple, Type, Union

import torch
from gsplat.rendering import rasterization
from pytorch_msssim import SSIM
from torch import Tensor
from torch.nn import Parameter

from nerfstudio.cameras.cameras import Cameras
from nerfstudio.data.scene_box import OrientedBox
from nerfstudio.engine.callbacks import TrainingCallback, TrainingCallbackAttributes, TrainingCallbackLocation
from nerfstudio.model_components.lib_bilagrid import BilateralGrid
from nerfstudio.models.splatfacto import (
    RGB2SH,
    SplatfactoModel,
    SplatfactoModelConfig,
    num_sh_bases,
    random_quat_tensor,
)
from nerfstudio.utils.colors import get_color
from nerfstudio.utils.rich_utils import CONSOLE

from plenoci_ns.render import Camera, Gaussians, render
from plenoci_ns.render._build import build_failures
from plenoci_ns.render.api import resolve_backend
from plenoci_ns.render.cpu import wait_policy_note
from plenoci_ns.splat.instance import (
    InstanceClusteringConfig,
    cluster_instances,
    mask_votes,
    colorize_ids,
    contrastive_instance_loss,
    feature_projection,
)
from plenoci_ns.splat.strategy import PlenociMCMCStrategy


def _build_failures() -> Dict[str, str]:
    """Compiled render backends that failed to build in this process (recorded in the checkpoint metadata)."""
    return build_failures()


#: ckpt["pipeline"] keys written by this model, defined once beside their reader
#: (`plenoci_ns.render.Gaussians.from_nerfstudio_checkpoint`).
from plenoci_ns.render.gaussians import INSTANCE_FEATURES_KEY, INSTANCE_IDS_KEY  # noqa: E402


def viewmat_from_c2w(c2w: Tensor) -> Tensor:
    """[C,4,4] world-to-camera (OpenCV axes, gsplat) from nerfstudio [C,3,4] camera-to-world (OpenGL axes)."""
    R = c2w[:, :3, :3] * torch.tensor([[[1, -1, -1]]], device=c2w.device, dtype=c2w.dtype)
    T = c2w[:, :3, 3:4]
    R_inv = R.transpose(1, 2)
    viewmat = torch.zeros(c2w.shape[0], 4, 4, device=c2w.device, dtype=c2w.dtype)
    viewmat[:, 3, 3] = 1.0
    viewmat[:, :3, :3] = R_inv
    viewmat[:, :3, 3:4] = -torch.bmm(R_inv, T)
    return viewmat


def downscale_mask(mask: Tensor, d: int) -> Tensor:
    """Nearest-neighbour downscale of an [H,W] id map to splatfacto's [H//d, W//d] training resolution."""
    if d <= 1:
        return mask
    H, W = mask.shape
    return mask[d // 2 :: d, d // 2 :: d][: H // d, : W // d]


@dataclass
class PlenociSplatModelConfig(SplatfactoModelConfig):
    """plenoci-splat: instance-aware 3DGUT splatfacto with MCMC densification (PlenoCI paper, sec. 5)."""

    _target: Type = field(default_factory=lambda: PlenociSplatModel)
    renderer: Literal["auto", "gsplat", "cpu", "reference"] = "auto"
    """Rasteriser: 'gsplat' (CUDA, 3DGUT eval3d), 'cpu' (plenoci_ns.render compiled CPU backend: C++/OpenMP, built on
    first use), 'reference' (plenoci_ns.render torch backend, any device, slow) or 'auto' (gsplat on CUDA; on CPU the
    compiled backend when it builds, else the reference with the build error reported). The renderer that ran is
    logged and stored in the checkpoint's metadata."""
    reference_culling: Literal["gsplat", "exact"] = "gsplat"
    """Culling of the reference renderer: 'gsplat' reproduces gsplat 1.5.3's 3DGUT culling and tile boxes, so that
    CPU and GPU training see the same Gaussian/pixel pairs; 'exact' keeps every pair that can reach alpha >= 1/255
    (see plenoci_ns.render.intersect)."""
    scale_eps: float = 1e-3
    """Scale epsilon of the paper's supplementary (S_ii = s_i + eps) in every forward and backward pass."""
    init_opacity: float = 0.5
    """Initial opacity of the Gaussians (gsplat's MCMC trainer uses 0.5; splatfacto 0.1)."""
    init_scale: float = 1.0
    """Initial scales are this factor times the mean distance to the 3 nearest neighbours."""
    cap_max: int = 1_000_000
    """MCMC: maximum number of Gaussians."""
    noise_lr: float = 5e5
    """MCMC: position noise scale (multiplied by the current learning rate of the means)."""
    mcmc_min_opacity: float = 0.005
    """MCMC: Gaussians at or below this opacity are 'dead' and relocated."""
    refine_start_iter: int = 500
    """MCMC: first step at which Gaussians are relocated / added (every refine_every steps)."""
    refine_stop_iter: int = 25_000
    """MCMC: no relocation / adding from this step on (the noise continues)."""
    opacity_reg: float = 0.01
    """MCMC: weight of the opacity regulariser  mean(|sigmoid(opacity)|)."""
    scale_reg: float = 0.01
    """MCMC: weight of the scale regulariser  mean(|exp(scale)|)."""
    instance_feature_dim: int = 8
    """Dimension of the per-Gaussian instance feature (0 disables instance features)."""
    instance_warmup: int = 2000
    """Steps before the contrastive instance loss starts (geometry settles first)."""
    instance_every: int = 1
    """Apply the instance loss every this many steps after the warm-up (renders features on those steps only)."""
    instance_loss_weight: float = 0.1
    """Weight of the contrastive instance loss."""
    instance_margin: float = 1.0
    """Separation margin between two masks' mean features."""
    instance_separation_weight: float = 1.0
    """Weight of the separation term relative to cohesion."""
    instance_num_pixels: int = 4096
    """Pixels sampled per image for the instance loss."""
    instance_min_alpha: float = 0.5
    """Pixels with lower accumulated opacity are left out of the instance loss."""
    instance_detach_geometry: bool = True
    """Only the features learn from the instance loss (geometry and opacity get no gradient from it)."""
    clustering: InstanceClusteringConfig = field(default_factory=InstanceClusteringConfig)
    """How Gaussians are grouped into instance ids (at every checkpoint save and at the end of training)."""
    seed: int = 0
    """Seed of initialisation and of the instance-loss pixel sampling."""


class PlenociSplatModel(SplatfactoModel):
    """Splatfacto with 3DGUT (gsplat / reference), MCMC, scale epsilon and instance features."""

    config: PlenociSplatModelConfig

    def __init__(self, *args, metadata: Optional[Dict[str, Any]] = None, **kwargs):
        self._plenoci_dataset_meta = dict((metadata or {}).get("plenoci", {}))
        super().__init__(*args, metadata=metadata, **kwargs)

    # --------------------------------------------------------------------------------------------- setup
    def populate_modules(self):
        cfg = self.config
        gen = torch.Generator().manual_seed(cfg.seed)
        if self.seed_points is not None and not cfg.random_init:
            means = self.seed_points[0].float().clone()
        else:
            means = (torch.rand((cfg.num_random, 3), generator=gen) - 0.5) * cfg.random_scale
        n = means.shape[0]
        distances, _ = self.k_nearest_sklearn(means, 3)
        avg_dist = torch.from_numpy(distances).mean(dim=-1, keepdim=True).clamp(min=1e-7)
        scales = torch.log(cfg.init_scale * avg_dist.repeat(1, 3))
        torch.manual_seed(cfg.seed)  # random_quat_tensor draws from the global generator
        quats = random_quat_tensor(n)
        dim_sh = num_sh_bases(cfg.sh_degree)
        if self.seed_points is not None and not cfg.random_init and self.seed_points[1].shape[0] > 0:
            shs = torch.zeros((n, dim_sh, 3))
            rgb = self.seed_points[1].float() / 255
            if cfg.sh_degree > 0:
                shs[:, 0, :3] = RGB2SH(rgb)
            else:
                shs[:, 0, :3] = torch.logit(rgb, eps=1e-10)
            features_dc, features_rest = shs[:, 0, :], shs[:, 1:, :]
        else:
            features_dc = torch.rand(n, 3, generator=gen)
            features_rest = torch.zeros((n, dim_sh - 1, 3))
        opacities = torch.logit(cfg.init_opacity * torch.ones(n, 1))
        params = {"means": means, "scales": scales, "quats": quats, "features_dc": features_dc,
                  "features_rest": features_rest, "opacities": opacities}
        if cfg.instance_feature_dim > 0:
            params["instance_features"] = 0.1 * torch.randn(n, cfg.instance_feature_dim, generator=gen)
        self.gauss_params = torch.nn.ParameterDict({k: Parameter(v) for k, v in params.items()})
        self.register_buffer("instance_ids", None)
        self._feature_view: Optional[Tuple[Tensor, Tensor, Tensor]] = None
        self._ids_valid_for: Optional[int] = None

        self.camera_optimizer = cfg.camera_optimizer.setup(num_cameras=self.num_train_data, device="cpu")

        # deferred: torchmetrics.image takes ~3 s to import; splatfacto defers it to here too
        from torchmetrics.image import PeakSignalNoiseRatio

        self.psnr = PeakSignalNoiseRatio(data_range=1.0)
        self.ssim = SSIM(data_range=1.0, size_average=True, channel=3)
        # LPIPS needs torchvision's pretrained AlexNet, which torchmetrics downloads when the metric is constructed:
        # built on first use (an evaluation), so that loading a model (ns-plenoci-view, ns-viewer, eval_setup) never
        # touches the network. Its frozen weights are not part of the checkpoint (load_state_dict drops lpips.*).
        self.lpips = None
        self._lpips_status = "not constructed (built at the first evaluation)"
        self.step = 0
        self.crop_box: Optional[OrientedBox] = None
        if cfg.background_color == "random":
            self.background_color = torch.tensor([0.1490, 0.1647, 0.2157])
        else:
            self.background_color = get_color(cfg.background_color)
        if cfg.use_bilateral_grid:
            self.bil_grids = BilateralGrid(num=self.num_train_data, grid_X=cfg.grid_shape[0],
                                           grid_Y=cfg.grid_shape[1], grid_W=cfg.grid_shape[2])
        self.strategy = PlenociMCMCStrategy(
            cap_max=cfg.cap_max, noise_lr=cfg.noise_lr, refine_start_iter=cfg.refine_start_iter,
            refine_stop_iter=cfg.refine_stop_iter, refine_every=cfg.refine_every,
            min_opacity=cfg.mcmc_min_opacity, verbose=False,
        )
        self.strategy_state = self.strategy.initialize_state()
        self._renderer_used: Optional[str] = None
        self._instance_gen = torch.Generator().manual_seed(cfg.seed + 1)

    # --------------------------------------------------------------------------------------------- params
    @property
    def instance_features(self) -> Optional[Tensor]:
        return self.gauss_params["instance_features"] if "instance_features" in self.gauss_params else None

    def get_gaussian_param_groups(self) -> Dict[str, List[Parameter]]:
        groups = super().get_gaussian_param_groups()
        if "instance_features" in self.gauss_params:
            groups["instance_features"] = [self.gauss_params["instance_features"]]
        return groups

    def _lpips_metric(self):
        """The LPIPS metric, constructed on first call (downloads AlexNet once where the network allows); None,
        with the reason in the checkpoint metadata, where it cannot be built."""
        if self.lpips is None and self._lpips_status.startswith("not constructed"):
            try:
                from torchmetrics.image.lpip import LearnedPerceptualImagePatchSimilarity  # on first use: see above

                self.lpips = LearnedPerceptualImagePatchSimilarity(normalize=True).to(self.device)
                self._lpips_status = "available"
            except Exception as e:  # noqa: BLE001 - reported, metric left out
                self._lpips_status = f"unavailable ({type(e).__name__}: {str(e)[:120]})"
                CONSOLE.log(f"[yellow]plenoci-splat: LPIPS metric disabled: pretrained AlexNet weights could not be "
                            f"loaded ({type(e).__name__}). PSNR/SSIM are still computed.")
        return self.lpips

    def state_dict(self, *args, **kwargs):  # the LPIPS network (frozen, pretrained) is not model state
        sd = super().state_dict(*args, **kwargs)
        for k in [k for k in sd if k.startswith("lpips.") or ".lpips." in k]:
            del sd[k]
        return sd

    def load_state_dict(self, dict, **kwargs):  # type: ignore  # noqa: A002 - nerfstudio's signature
        dict = {k: v for k, v in dict.items() if not k.startswith("lpips.")}  # older checkpoints carried AlexNet
        n = dict["gauss_params.means"].shape[0]
        for name, param in self.gauss_params.items():
            self.gauss_params[name] = Parameter(torch.zeros((n,) + param.shape[1:], device=self.device))
        if "instance_ids" in dict:
            self.instance_ids = torch.zeros(n, dtype=torch.int64, device=self.device)
        # SplatfactoModel.load_state_dict sets step=30000 (full SH degree, full resolution) for inference;
        # PlenociTrainer restores the true step when resuming.
        self.step = 30000
        torch.nn.Module.load_state_dict(self, dict, **kwargs)
        self._ids_valid_for = n if self.instance_ids is not None else None
        self._feature_view = None

    # --------------------------------------------------------------------------------------------- callbacks
    def get_training_callbacks(self, training_callback_attributes: TrainingCallbackAttributes) -> List[TrainingCallback]:
        return [
            TrainingCallback([TrainingCallbackLocation.BEFORE_TRAIN_ITERATION], self.step_cb,
                             args=[training_callback_attributes.optimizers]),
            TrainingCallback([TrainingCallbackLocation.AFTER_TRAIN_ITERATION], self.step_post_backward),
        ]

    def step_post_backward(self, step):
        """MCMC after the optimiser step, as gsplat's simple_trainer does it (lr = current means learning rate)."""
        assert step == self.step
        n_before = self.num_points
        lr = self.optimizers["means"].param_groups[0]["lr"]
        self.strategy.step_post_backward(params=self.gauss_params, optimizers=self.optimizers,
                                         state=self.strategy_state, step=step, info={}, lr=lr)
        refined = self.strategy.refine_start_iter < step < self.strategy.refine_stop_iter and \
            step % self.strategy.refine_every == 0
        if refined or self.num_points != n_before:
            self.invalidate_instances()

    def invalidate_instances(self) -> None:
        """Instance ids no longer match the Gaussians (MCMC moved or added some): drop them until re-clustered."""
        self.instance_ids = None
        self._ids_valid_for = None
        self._feature_view = None

    # --------------------------------------------------------------------------------------------- clustering
    @torch.no_grad()
    def cluster_instances(self, views: Optional[Sequence[Tuple[Camera, Tensor]]] = None) -> Optional[Tensor]:
        """Group the Gaussians into instance ids (features + position) and store them (``_model.instance_ids``).

        ``views``: the training views as (camera, [H, W] instance mask) pairs; with ``clustering.merge_by_masks``
        the masks' multi-view affinity merges superpoints first (`cluster_instances`)."""
        feats = self.instance_features
        if feats is None:
            return None
        ccfg = self.config.clustering
        votes = None
        if ccfg.merge_by_masks:
            if views:
                backend = self._render_backend() if self.device.type == "cpu" else "auto"
                votes = mask_votes(self._reference_gaussians(self.gauss_params), views, backend=backend,
                                   culling=self.config.reference_culling, scale_eps=self.config.scale_eps, sh_degree=0)
                CONSOLE.log(f"plenoci-splat: clustering with the instance masks' votes of {len(votes)} training views "
                            f"({ccfg.vote_masks} masks, clustering.merge_by_masks)")
            else:
                CONSOLE.log("plenoci-splat: clustering.merge_by_masks is on but no training views with instance masks "
                            "were given: the instance ids are clustered by features only")
        ids = cluster_instances(self.means, feats, torch.sigmoid(self.opacities).reshape(-1), ccfg, votes=votes)
        self.instance_ids = ids.to(self.device)
        self._ids_valid_for = self.num_points
        self._feature_view = None
        return self.instance_ids

    def plenoci_metadata(self) -> Dict[str, Any]:
        """What the checkpoint records next to the weights (ckpt["plenoci"])."""
        meta = dict(self._plenoci_dataset_meta)
        meta.update({
            "method": "plenoci-splat",
            "renderer": self._renderer_used or "not yet used",
            "renderer_build_failures": _build_failures(),
            "mcmc_backend": self.strategy.last_backend,
            "scale_eps": self.config.scale_eps,
            "instance_feature_dim": self.config.instance_feature_dim,
            "num_instances": int(self.instance_ids.max().item()) + 1 if self.instance_ids is not None
            and self.instance_ids.numel() else 0,
            "lpips": self._lpips_status,
            "keys": {"instance_features": INSTANCE_FEATURES_KEY, "instance_ids": INSTANCE_IDS_KEY},
        })
        return meta

    # --------------------------------------------------------------------------------------------- rendering
    def _use_gsplat(self) -> bool:
        r = self.config.renderer
        if r == "cpu" and self.device.type != "cpu":
            raise RuntimeError(f"plenoci-splat: renderer='cpu' renders CPU tensors but the model is on {self.device}; "
                               "use --machine.device-type cpu, or --pipeline.model.renderer auto/gsplat on a GPU")
        if r == "gsplat":
            if self.device.type != "cuda":
                raise RuntimeError("plenoci-splat: renderer='gsplat' needs CUDA (gsplat has no CPU kernels); use "
                                   "--pipeline.model.renderer reference (or auto) on this machine")
            return True
        if r in ("reference", "cpu"):
            return False
        return self.device.type == "cuda"

    def _want_instance_loss(self) -> bool:
        c = self.config
        return (self.training and c.instance_feature_dim > 0 and self.step >= c.instance_warmup
                and (self.step - c.instance_warmup) % max(c.instance_every, 1) == 0)

    def get_outputs(self, camera: Cameras) -> Dict[str, Union[torch.Tensor, List]]:
        if not isinstance(camera, Cameras):
            print("Called get_outputs with not a camera")
            return {}
        if self.training:
            assert camera.shape[0] == 1, "Only one camera at a time"
            c2w = self.camera_optimizer.apply_to_camera(camera)
        else:
            c2w = camera.camera_to_worlds
        crop_ids = None
        if self.crop_box is not None and not self.training:
            crop_ids = self.crop_box.within(self.means).squeeze()
            if crop_ids.sum() == 0:
                return self.get_empty_outputs(int(camera.width.item()), int(camera.height.item()),
                                              self.background_color)
        p = {k: (v[crop_ids] if crop_ids is not None else v) for k, v in self.gauss_params.items()}

        d = self._get_downscale_factor()
        camera.rescale_output_resolution(1 / d)
        K = camera.get_intrinsics_matrices().to(self.device)
        W, H = int(camera.width.item()), int(camera.height.item())
        camera.rescale_output_resolution(d)
        self.last_size = (H, W)

        if self.config.sh_degree > 0:
            sh_degree = min(self.step // self.config.sh_degree_interval, self.config.sh_degree)
        else:
            sh_degree = None
        want_depth = self.config.output_depth_during_training or not self.training
        want_feats = self._want_instance_loss() or (not self.training and self.instance_features is not None)
        background = self._get_background_color()

        if self._use_gsplat():
            rgb, alpha, depth, feats = self._render_gsplat(p, c2w, K, W, H, sh_degree, want_depth, want_feats)
            self._renderer_used = "gsplat-3dgut-eval3d"
        else:
            rgb, alpha, depth, feats = self._render_reference(p, c2w, K, W, H, sh_degree, want_depth, want_feats)

        rgb = torch.clamp(rgb + (1 - alpha) * background, 0.0, 1.0)
        if self.config.use_bilateral_grid and self.training:
            if camera.metadata is not None and "cam_idx" in camera.metadata:
                rgb = self._apply_bilateral_grid(rgb[None], camera.metadata["cam_idx"], H, W)[0]
        out: Dict[str, Any] = {"rgb": rgb, "accumulation": alpha}
        if depth is not None:
            out["depth"] = torch.where(alpha > 0, depth, depth.detach().max())
        else:
            out["depth"] = None
        if feats is not None:
            out["instance_features_raw"] = feats
            if not self.training:
                out["instance_features"] = self._feature_rgb(feats, alpha)
        if not self.training and self.instance_ids is not None and self._ids_valid_for == self.num_points:
            out["instance"] = self._render_instances(p, c2w, K, W, H, crop_ids)
        if background.shape[0] == 3 and not self.training:
            background = background.expand(H, W, 3)
        out["background"] = background
        return out

    def _scales(self, p) -> Tensor:
        return torch.exp(p["scales"]) + self.config.scale_eps

    def _render_gsplat(self, p, c2w, K, W, H, sh_degree, want_depth, want_feats):
        viewmat = viewmat_from_c2w(c2w)
        colors = torch.cat((p["features_dc"][:, None, :], p["features_rest"]), dim=1)
        if sh_degree is None:
            colors = torch.sigmoid(colors).squeeze(1)
        opac = torch.sigmoid(p["opacities"]).squeeze(-1)
        scales = self._scales(p)
        common = dict(viewmats=viewmat, Ks=K, width=W, height=H, packed=False, near_plane=0.01, far_plane=1e10,
                      sparse_grad=False, absgrad=False, rasterize_mode=self.config.rasterize_mode,
                      with_ut=True, with_eval3d=True)
        render, alpha, _ = rasterization(means=p["means"], quats=p["quats"], scales=scales, opacities=opac,
                                         colors=colors, render_mode="RGB", sh_degree=sh_degree, **common)
        rgb, alpha = render[0, ..., :3], alpha[0]
        extra = []
        if want_feats:
            extra.append(p["instance_features"])
        if want_depth:
            z = (p["means"] @ viewmat[0, :3, :3].T + viewmat[0, :3, 3])[:, 2:3]
            extra.append(z.detach())
        depth = feats = None
        if extra:
            geo_detach = self.config.instance_detach_geometry or not want_feats
            g = {k: (p[k].detach() if geo_detach else p[k]) for k in ("means", "quats", "opacities")}
            ch = torch.cat(extra, dim=-1)
            pad = (-ch.shape[-1]) % 3
            if pad:
                ch = torch.cat([ch, ch.new_zeros(ch.shape[0], pad)], dim=-1)
            out, a2, _ = rasterization(means=g["means"], quats=g["quats"],
                                       scales=scales.detach() if geo_detach else scales,
                                       opacities=torch.sigmoid(g["opacities"]).squeeze(-1), colors=ch,
                                       render_mode="RGB", sh_degree=None, channel_chunk=3, **common)
            out = out[0]
            i = 0
            if want_feats:
                fd = p["instance_features"].shape[1]
                feats, i = out[..., :fd], fd
            if want_depth:
                depth = out[..., i : i + 1] / a2[0].clamp(min=1e-10)
        return rgb, alpha, depth, feats

    def _reference_gaussians(self, p, detach_geometry: bool = False):
        g = {k: p[k] for k in ("means", "quats", "scales", "opacities", "features_dc", "features_rest")}
        if self.config.sh_degree == 0:  # splatfacto's sigmoid colours, written as an SH DC term
            g["features_dc"] = RGB2SH(torch.sigmoid(g["features_dc"]))
            g["features_rest"] = g["features_rest"][:, :0]
        if detach_geometry:
            g = {k: v.detach() for k, v in g.items()}
        return Gaussians(**g)

    def _reference_camera(self, c2w, K, W, H):
        return Camera(c2w=c2w[0], fx=float(K[0, 0, 0]), fy=float(K[0, 1, 1]), cx=float(K[0, 0, 2]),
                      cy=float(K[0, 1, 2]), width=W, height=H)

    def _render_backend(self) -> str:
        """plenoci_ns.render backend of the non-gsplat path: 'cpu' (compiled) or 'torch' (reference); logged once and
        recorded (``_renderer_used``, checkpoint metadata)."""
        r = self.config.renderer
        if r == "reference" or self.device.type != "cpu":
            backend = "torch"
        elif r == "cpu":
            backend = "cpu"
        else:  # auto on CPU: the compiled backend when it builds (a build failure is reported once, with the fix)
            backend = resolve_backend(self.means, "auto")
        used = "cpu-compiled" if backend == "cpu" else "reference-torch"
        if self._renderer_used != used:
            why = ""
            if backend == "torch" and r == "auto" and "cpu" in build_failures():
                why = " (the compiled CPU backend failed to build, see the warning above)"
            name = "compiled CPU (C++/OpenMP)" if backend == "cpu" else "reference (torch)"
            if backend == "cpu":
                why += wait_policy_note()
            CONSOLE.log(f"plenoci-splat: rendering with the {name} 3DGUT renderer, backend='{backend}', on "
                        f"{self.device}{why}")
            self._renderer_used = used
        return backend

    def _render_reference(self, p, c2w, K, W, H, sh_degree, want_depth, want_feats):
        cam = self._reference_camera(c2w, K, W, H)
        g = self._reference_gaussians(p)
        kw = dict(backend=self._render_backend(), sh_degree=sh_degree or 0,
                  scale_eps=self.config.scale_eps, near_plane=0.01,
                  culling=self.config.reference_culling)
        if want_feats and not self.config.instance_detach_geometry:
            out = render(g, cam, features=p["instance_features"], **kw)
            return out["rgb"], out["alpha"], (out["depth_z"] if want_depth else None), out["features"]
        out = render(g, cam, **kw)
        feats = None
        if want_feats:
            gd = self._reference_gaussians(p, detach_geometry=True)
            feats = render(gd, cam, features=p["instance_features"], **kw)["features"]
        return out["rgb"], out["alpha"], (out["depth_z"] if want_depth else None), feats

    @torch.no_grad()
    def _render_instances(self, p, c2w, K, W, H, crop_ids) -> Tensor:
        ids = self.instance_ids if crop_ids is None else self.instance_ids[crop_ids]
        n_ids = int(self.instance_ids.max().item()) + 1 if self.instance_ids.numel() else 1
        if self._use_gsplat():
            col = colorize_ids(ids, n_ids).to(self.device)
            out, _, _ = rasterization(
                means=p["means"], quats=p["quats"], scales=self._scales(p),
                opacities=torch.sigmoid(p["opacities"]).squeeze(-1), colors=col, viewmats=viewmat_from_c2w(c2w),
                Ks=K, width=W, height=H, packed=False, near_plane=0.01, sh_degree=None, with_ut=True,
                with_eval3d=True, render_mode="RGB")
            return out[0].clamp(0, 1)
        out = render(self._reference_gaussians(p), self._reference_camera(c2w, K, W, H), backend=self._render_backend(),
                     scale_eps=self.config.scale_eps, sh_degree=0, culling=self.config.reference_culling)
        dom = out["dominant_id"]
        pix_ids = torch.where(dom >= 0, ids.to(dom.device)[dom.clamp(min=0)], torch.full_like(dom, -1))
        return colorize_ids(pix_ids, n_ids)

    def _feature_rgb(self, feats: Tensor, alpha: Tensor) -> Tensor:
        if self._feature_view is None or self._feature_view[0].shape[0] != feats.shape[-1]:
            self._feature_view = feature_projection(self.instance_features)
        mu, basis, scale = (t.to(feats.device) for t in self._feature_view)
        f = feats / alpha.clamp(min=1e-6)
        proj = ((f - mu) @ basis) / (2 * scale) + 0.5
        return (proj.clamp(0, 1) * (alpha > 1e-3)).float()

    # --------------------------------------------------------------------------------------------- losses
    def get_loss_dict(self, outputs, batch, metrics_dict=None) -> Dict[str, torch.Tensor]:
        loss_dict = super().get_loss_dict(outputs, batch, metrics_dict)
        if self.training:
            if self.config.opacity_reg > 0:
                loss_dict["mcmc_opacity_reg"] = self.config.opacity_reg * torch.sigmoid(self.opacities).abs().mean()
            if self.config.scale_reg > 0:
                loss_dict["mcmc_scale_reg"] = self.config.scale_reg * torch.exp(self.scales).abs().mean()
            feats = outputs.get("instance_features_raw")
            if feats is not None and self._want_instance_loss():
                if "instance_mask" not in batch:
                    raise KeyError("plenoci-splat: the batch has no 'instance_mask'. Train with the plenoci "
                                   "datamanager (ns-train plenoci-splat sets it up) or set "
                                   "--pipeline.model.instance-feature-dim 0")
                mask = downscale_mask(batch["instance_mask"].to(self.device), self._get_downscale_factor())
                alpha = outputs["accumulation"].detach()[..., 0]
                if mask.shape != alpha.shape:
                    raise ValueError(f"instance mask {tuple(mask.shape)} and render {tuple(alpha.shape)} differ")
                mask = torch.where(alpha >= self.config.instance_min_alpha, mask, torch.full_like(mask, -1))
                f = feats / alpha.clamp(min=1e-6)[..., None]
                loss, stats = contrastive_instance_loss(
                    f, mask, num_pixels=self.config.instance_num_pixels, margin=self.config.instance_margin,
                    separation_weight=self.config.instance_separation_weight, generator=self._instance_gen)
                loss_dict["instance_loss"] = self.config.instance_loss_weight * loss
                if metrics_dict is not None:
                    metrics_dict.update({f"instance_{k}": v for k, v in stats.items()})
        return loss_dict

    def get_image_metrics_and_images(self, outputs, batch):
        gt_rgb = self.composite_with_background(self.get_gt_img(batch["image"]), outputs["background"])
        predicted_rgb = outputs["rgb"]
        combined_rgb = torch.cat([gt_rgb, predicted_rgb], dim=1)
        gt = torch.moveaxis(gt_rgb, -1, 0)[None, ...]
        pred = torch.moveaxis(predicted_rgb, -1, 0)[None, ...]
        metrics = {"psnr": float(self.psnr(gt, pred).item()), "ssim": float(self.ssim(gt, pred))}
        lpips = self._lpips_metric()
        if lpips is not None:
            metrics["lpips"] = float(lpips(gt.to(self.device), pred.to(self.device)))
        images = {"img": combined_rgb}
        if "instance" in outputs:
            images["instance"] = outputs["instance"]
        return metrics, images
