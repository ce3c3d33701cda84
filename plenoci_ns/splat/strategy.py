"""MCMC densification (Kheradmand et al. 2024) for plenoci-splat, on CUDA and on CPU.

gsplat 1.5.3's `MCMCStrategy` does three things after each optimiser step: relocate dead Gaussians onto live ones
(`ops.relocate`), add new ones sampled by opacity (`ops.sample_add`), and perturb positions with noise shaped by
each Gaussian's covariance (`ops.inject_noise_to_position`). Two of its building blocks are CUDA kernels
(`relocation.compute_relocation`, eq. 9 of the MCMC paper, and `quat_scale_to_covar_preci`), so gsplat's strategy
cannot run on a CPU.

`PlenociMCMCStrategy` subclasses gsplat's `MCMCStrategy` and keeps its schedule and parameters; on CUDA tensors it
calls gsplat's own operations unchanged; on any other device it calls the PyTorch operations below, which follow
gsplat's code line by line (same random draws in the same order, same clamps, same optimiser-state handling).
`tests/test_splat_strategy.py` checks them against each other on the GPU machine (`-m gpu`) and on their own on CPU.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Dict, Optional, Union

import torch
import torch.nn.functional as F
from torch import Tensor

from plenoci_ns.compat import require_gsplat
from plenoci_ns.render.intersect import quat_to_rotmat  # the one implementation (wxyz, normalised)

require_gsplat()  # refuse gsplat < 1.5.2 (nerfstudio 1.1.5's pin, no 3DGUT) before anything is built on it

from gsplat.strategy import MCMCStrategy  # noqa: E402
from gsplat.strategy.ops import _multinomial_sample, _update_param_with_optimizer  # noqa: E402

ParamDict = Union[Dict[str, torch.nn.Parameter], torch.nn.ParameterDict]


# ------------------------------------------------------------------------------------------- building blocks
def covariance_torch(quats: Tensor, scales: Tensor) -> Tensor:
    """[N, 3, 3] world covariances ``R S S^T R^T`` (gsplat's `quat_scale_to_covar_preci(..., triu=False)`)."""
    M = quat_to_rotmat(quats) * scales[..., None, :]
    return torch.einsum("...ij,...kj->...ik", M, M)


def compute_relocation_torch(opacities: Tensor, scales: Tensor, ratios: Tensor, binoms: Tensor):
    """Eq. (9) of "3D Gaussian Splatting as Markov Chain Monte Carlo", as gsplat's `relocation_kernel` computes it.

    A Gaussian sampled ``n`` times is split into ``n`` copies with opacity ``1 - (1 - o)^(1/n)`` and scales
    ``s * o / sum_{i=1..n} sum_{k=0..i-1} C(i-1, k) (-1)^k / sqrt(k+1) * o_new^(k+1)``.

    Args: opacities [N] in (0,1); scales [N,3] (linear, not log); ratios [N] copy counts (clamped to [1, n_max]
    in place, as gsplat does); binoms [n_max, n_max] binomial table. Returns (new_opacities [N], new_scales [N,3]).
    """
    n_max = binoms.shape[0]
    ratios.clamp_(min=1, max=n_max)
    n = ratios.long()
    new_op = 1.0 - torch.pow(1.0 - opacities, 1.0 / n.to(opacities.dtype))
    # sum over i=1..n of binoms[i-1, k] for k <= i-1 == cumulative row sums of the (lower triangular) table
    cum = torch.cumsum(binoms.to(opacities.dtype), dim=0)  # cum[m, k] = sum_{j<=m} C(j, k)
    coef = cum[n - 1]  # [N, n_max]
    k = torch.arange(n_max, device=opacities.device, dtype=opacities.dtype)
    sign = torch.where(k.long() % 2 == 0, 1.0, -1.0).to(opacities.dtype)
    powers = new_op[:, None] ** (k[None, :] + 1.0)
    valid = k[None, :] < n[:, None].to(opacities.dtype)
    terms = torch.where(valid, coef * sign[None, :] / torch.sqrt(k[None, :] + 1.0) * powers, torch.zeros_like(powers))
    denom = terms.sum(dim=1)
    new_scales = (opacities / denom)[:, None] * scales
    return new_op, new_scales


# ------------------------------------------------------------------------------------------- operations
def _sample_and_split(params: ParamDict, binoms: Tensor, n: int, min_opacity: float, among: Optional[Tensor] = None):
    """Shared by relocate and sample_add (as in gsplat's ops): draw ``n`` Gaussians with probability ~ opacity
    (from ``among`` when given), and compute the opacity and scales of the split copies (MCMC paper eq. 9).
    Returns (sampled_idxs [n], new_opacities [n] clamped to [min_opacity, 1 - eps], new_scales [n,3] linear)."""
    opacities = torch.sigmoid(params["opacities"])
    probs = (opacities if among is None else opacities[among]).flatten()
    sampled_idxs = _multinomial_sample(probs, n, replacement=True)
    if among is not None:
        sampled_idxs = among[sampled_idxs]
    new_opacities, new_scales = compute_relocation_torch(
        opacities=opacities[sampled_idxs].flatten(),
        scales=torch.exp(params["scales"])[sampled_idxs],
        ratios=torch.bincount(sampled_idxs)[sampled_idxs] + 1,
        binoms=binoms,
    )
    eps = torch.finfo(torch.float32).eps
    return sampled_idxs, torch.clamp(new_opacities, max=1.0 - eps, min=min_opacity), new_scales


@torch.no_grad()
def relocate_torch(params: ParamDict, optimizers: Dict[str, torch.optim.Optimizer], state: Dict[str, Tensor],
                   mask: Tensor, binoms: Tensor, min_opacity: float = 0.005) -> None:
    """gsplat `ops.relocate` without CUDA: dead Gaussians (``mask``) take the place of live ones sampled by opacity.

    Every parameter in ``params`` follows (instance features included); optimiser moments of the sampled
    Gaussians are zeroed, as in gsplat.
    """
    dead_indices = mask.nonzero(as_tuple=True)[0]
    alive_indices = (~mask).nonzero(as_tuple=True)[0]
    sampled_idxs, new_opacities, new_scales = _sample_and_split(params, binoms, len(dead_indices), min_opacity,
                                                                among=alive_indices)

    def param_fn(name: str, p: Tensor) -> Tensor:
        if name == "opacities":
            p[sampled_idxs] = torch.logit(new_opacities).reshape(p[sampled_idxs].shape)
        elif name == "scales":
            p[sampled_idxs] = torch.log(new_scales)
        p[dead_indices] = p[sampled_idxs]
        return torch.nn.Parameter(p, requires_grad=p.requires_grad)

    def optimizer_fn(key: str, v: Tensor) -> Tensor:
        v[sampled_idxs] = 0
        return v

    _update_param_with_optimizer(param_fn, optimizer_fn, params, optimizers)
    for k, v in state.items():
        if isinstance(v, torch.Tensor):
            v[sampled_idxs] = 0


@torch.no_grad()
def sample_add_torch(params: ParamDict, optimizers: Dict[str, torch.optim.Optimizer], state: Dict[str, Tensor],
                     n: int, binoms: Tensor, min_opacity: float = 0.005) -> None:
    """gsplat `ops.sample_add` without CUDA: ``n`` new Gaussians copied from ones sampled by opacity."""
    sampled_idxs, new_opacities, new_scales = _sample_and_split(params, binoms, n, min_opacity)

    def param_fn(name: str, p: Tensor) -> Tensor:
        if name == "opacities":
            p[sampled_idxs] = torch.logit(new_opacities).reshape(p[sampled_idxs].shape)
        elif name == "scales":
            p[sampled_idxs] = torch.log(new_scales)
        p_new = torch.cat([p, p[sampled_idxs]])
        return torch.nn.Parameter(p_new, requires_grad=p.requires_grad)

    def optimizer_fn(key: str, v: Tensor) -> Tensor:
        v_new = torch.zeros((len(sampled_idxs), *v.shape[1:]), device=v.device, dtype=v.dtype)
        return torch.cat([v, v_new])

    _update_param_with_optimizer(param_fn, optimizer_fn, params, optimizers)
    for k, v in state.items():
        if isinstance(v, torch.Tensor):
            v_new = torch.zeros((len(sampled_idxs), *v.shape[1:]), device=v.device, dtype=v.dtype)
            state[k] = torch.cat((v, v_new))


@torch.no_grad()
def inject_noise_to_position_torch(params: ParamDict, optimizers: Dict[str, torch.optim.Optimizer],
                                   state: Dict[str, Tensor], scaler: float) -> None:
    """gsplat `ops.inject_noise_to_position` without CUDA: ``means += Sigma @ (randn * sigmoid_k(1 - o) * scaler)``."""
    opacities = torch.sigmoid(params["opacities"].flatten())
    scales = torch.exp(params["scales"])
    covars = covariance_torch(params["quats"], scales)

    def op_sigmoid(x, k=100, x0=0.995):
        return 1 / (1 + torch.exp(-k * (x - x0)))

    noise = torch.randn_like(params["means"]) * (op_sigmoid(1 - opacities)).unsqueeze(-1) * scaler
    noise = torch.einsum("bij,bj->bi", covars, noise)
    params["means"].add_(noise)


# ------------------------------------------------------------------------------------------- strategy
@dataclass
class PlenociMCMCStrategy(MCMCStrategy):
    """gsplat's `MCMCStrategy` (same fields, same schedule) whose operations also run on CPU.

    On CUDA parameters gsplat's own CUDA operations run; elsewhere the PyTorch operations of this module run.
    ``last_backend`` says which ("gsplat-cuda" or "torch"), so that the model can record it.
    """

    last_backend: str = "none"

    def _on_cuda(self, params: ParamDict) -> bool:
        return params["means"].is_cuda

    def step_post_backward(self, params: ParamDict, optimizers: Dict[str, torch.optim.Optimizer],
                           state: Dict[str, Any], step: int, info: Dict[str, Any], lr: float):
        if self._on_cuda(params):
            self.last_backend = "gsplat-cuda"
            return super().step_post_backward(params, optimizers, state, step, info, lr)
        self.last_backend = "torch"
        state["binoms"] = state["binoms"].to(params["means"].device)
        binoms = state["binoms"]
        if self.refine_start_iter < step < self.refine_stop_iter and step % self.refine_every == 0:
            n_relocated = self._relocate_gs(params, optimizers, binoms)
            if self.verbose:
                print(f"Step {step}: Relocated {n_relocated} GSs.")
            n_new = self._add_new_gs(params, optimizers, binoms)
            if self.verbose:
                print(f"Step {step}: Added {n_new} GSs. Now having {len(params['means'])} GSs.")
        inject_noise_to_position_torch(params=params, optimizers=optimizers, state={}, scaler=lr * self.noise_lr)

    @torch.no_grad()
    def _relocate_gs(self, params: ParamDict, optimizers, binoms: Tensor) -> int:
        if self._on_cuda(params):
            return super()._relocate_gs(params, optimizers, binoms)
        opacities = torch.sigmoid(params["opacities"].flatten())
        dead_mask = opacities <= self.min_opacity
        n_gs = int(dead_mask.sum().item())
        if n_gs > 0 and n_gs < len(dead_mask):
            relocate_torch(params=params, optimizers=optimizers, state={}, mask=dead_mask, binoms=binoms,
                           min_opacity=self.min_opacity)
        return n_gs

    @torch.no_grad()
    def _add_new_gs(self, params: ParamDict, optimizers, binoms: Tensor) -> int:
        if self._on_cuda(params):
            return super()._add_new_gs(params, optimizers, binoms)
        current = len(params["means"])
        n_target = min(self.cap_max, int(1.05 * current))
        n_gs = max(0, n_target - current)
        if n_gs > 0:
            sample_add_torch(params=params, optimizers=optimizers, state={}, n=n_gs, binoms=binoms,
                             min_opacity=self.min_opacity)
        return n_gs
