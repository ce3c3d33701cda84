"""MCMC operations: the PyTorch versions (CPU path) on their own, and against gsplat's CUDA ones on the GPU."""

from __future__ import annotations

import math

import pytest
import torch

from plenoci_ns.splat.strategy import (
    PlenociMCMCStrategy,
    compute_relocation_torch,
    covariance_torch,
    inject_noise_to_position_torch,
    relocate_torch,
    sample_add_torch,
)


def _binoms(n_max=51, device="cpu"):
    b = torch.zeros(n_max, n_max)
    for n in range(n_max):
        for k in range(n + 1):
            b[n, k] = math.comb(n, k)
    return b.to(device)


def _params(n=64, device="cpu", seed=0, feat_dim=4):
    g = torch.Generator().manual_seed(seed)
    p = {
        "means": torch.randn(n, 3, generator=g),
        "scales": torch.randn(n, 3, generator=g) * 0.3 - 2,
        "quats": torch.randn(n, 4, generator=g),
        "opacities": torch.randn(n, 1, generator=g) * 2,
        "features_dc": torch.rand(n, 3, generator=g),
        "features_rest": torch.zeros(n, 15, 3),
        "instance_features": torch.randn(n, feat_dim, generator=g),
    }
    params = torch.nn.ParameterDict({k: torch.nn.Parameter(v.to(device)) for k, v in p.items()})
    opts = {k: torch.optim.Adam([v], lr=1e-3) for k, v in params.items()}
    # give every optimiser some state
    loss = sum((v**2).sum() for v in params.values())
    loss.backward()
    for o in opts.values():
        o.step()
    return params, opts


def test_compute_relocation_matches_mcmc_paper_eq9():
    b = _binoms()
    g = torch.Generator().manual_seed(1)
    o = torch.rand(40, generator=g) * 0.98 + 0.01
    s = torch.rand(40, 3, generator=g)
    r = torch.randint(1, 8, (40,), generator=g)
    new_o, new_s = compute_relocation_torch(o, s, r.clone(), b)
    for i in range(40):
        n = int(r[i])
        op = 1 - (1 - float(o[i])) ** (1 / n)
        denom = sum(math.comb(j - 1, k) * (-1) ** k / math.sqrt(k + 1) * op ** (k + 1)
                    for j in range(1, n + 1) for k in range(j))
        assert float(new_o[i]) == pytest.approx(op, rel=1e-5)
        assert torch.allclose(new_s[i], float(o[i]) / denom * s[i], rtol=1e-4)
    # n = 1 copy leaves a Gaussian unchanged
    o1, s1 = compute_relocation_torch(o, s, torch.ones(40, dtype=torch.long), b)
    assert torch.allclose(o1, o) and torch.allclose(s1, s, rtol=1e-5)


def test_relocate_moves_dead_onto_live_and_carries_features():
    torch.manual_seed(0)
    params, opts = _params()
    params["opacities"].data[:10] = -10.0  # dead
    dead = torch.sigmoid(params["opacities"].flatten()) <= 0.005
    before = {k: v.detach().clone() for k, v in params.items()}
    relocate_torch(params, opts, {}, dead, _binoms(), min_opacity=0.005)
    live = (~dead).nonzero().flatten()
    sources = []
    for i in dead.nonzero().flatten().tolist():
        # a dead Gaussian is now a copy of some live one: same mean, quaternion, colour AND instance feature
        d = (params["means"][i].detach() - before["means"][live]).norm(dim=-1)
        j = int(live[d.argmin()])
        assert float(d.min()) == 0.0
        for k in ("quats", "features_dc", "instance_features"):
            assert torch.equal(params[k][i].detach(), before[k][j]), k
        assert torch.equal(params["opacities"][i], params["opacities"][j])
        sources.append(j)
    for k, p in params.items():  # optimisers follow the new Parameter objects; as gsplat, the moments of the
        assert opts[k].param_groups[0]["params"][0] is p  # sampled (source) Gaussians are zeroed
        st = opts[k].state[p]
        assert st["exp_avg"].shape == p.shape
        assert float(st["exp_avg"][sources].abs().sum()) == 0.0


def test_sample_add_grows_every_parameter_and_state():
    torch.manual_seed(0)
    params, opts = _params(n=50)
    sample_add_torch(params, opts, {}, 7, _binoms(), min_opacity=0.005)
    for k, p in params.items():
        assert p.shape[0] == 57, k
        st = opts[k].state[p]
        assert st["exp_avg"].shape[0] == 57 and float(st["exp_avg"][50:].abs().sum()) == 0.0


def test_noise_is_shaped_by_covariance_and_spares_opaque_gaussians():
    torch.manual_seed(0)
    params, opts = _params(n=200)
    params["opacities"].data[:100] = 8.0  # opaque: sigmoid gate ~ 0
    params["opacities"].data[100:] = -8.0  # transparent: gate ~ 1
    m0 = params["means"].detach().clone()
    torch.manual_seed(3)
    inject_noise_to_position_torch(params, opts, {}, scaler=1.0)
    delta = params["means"].detach() - m0
    assert float(delta[:100].abs().max()) < 1e-6
    torch.manual_seed(3)
    eps = torch.randn(200, 3)
    cov = covariance_torch(params["quats"].detach(), torch.exp(params["scales"].detach()))
    gate = 1 / (1 + torch.exp(-100 * ((1 - torch.sigmoid(params["opacities"].detach().flatten())) - 0.995)))
    expect = torch.einsum("bij,bj->bi", cov, eps * gate[:, None])
    assert torch.allclose(delta[100:], expect[100:], atol=1e-6, rtol=1e-4)


def test_strategy_cpu_schedule_refines_and_records_backend():
    torch.manual_seed(0)
    params, opts = _params(n=100)
    params["opacities"].data[:5] = -10.0
    st = PlenociMCMCStrategy(cap_max=103, refine_start_iter=0, refine_every=10, refine_stop_iter=100)
    state = st.initialize_state()
    st.step_post_backward(params, opts, state, step=10, info={}, lr=1e-4)
    assert st.last_backend == "torch"
    assert params["means"].shape[0] == 103  # +5% capped at cap_max
    assert float(torch.sigmoid(params["opacities"][:5]).min()) > 0.005  # dead ones relocated
    n = params["means"].shape[0]
    st.step_post_backward(params, opts, state, step=11, info={}, lr=1e-4)  # not a refine step
    assert params["means"].shape[0] == n


# ------------------------------------------------------------------------------------------- GPU: vs gsplat
@pytest.mark.gpu
def test_torch_ops_match_gsplat_cuda_ops():
    from gsplat.relocation import compute_relocation
    from gsplat.strategy.ops import inject_noise_to_position, relocate, sample_add

    dev = "cuda"
    b = _binoms(device=dev)
    g = torch.Generator().manual_seed(2)
    o = (torch.rand(500, generator=g) * 0.98 + 0.01).to(dev)
    s = torch.rand(500, 3, generator=g).to(dev)
    r = torch.randint(1, 6, (500,), generator=g).to(dev)
    a_o, a_s = compute_relocation(o, s, r.clone(), b)
    t_o, t_s = compute_relocation_torch(o, s, r.clone(), b)
    assert torch.allclose(a_o, t_o, rtol=1e-5, atol=1e-7) and torch.allclose(a_s, t_s, rtol=1e-4, atol=1e-7)

    for op in ("relocate", "sample_add", "noise"):
        pa, oa = _params(n=300, device=dev, seed=5)
        pb, ob = _params(n=300, device=dev, seed=5)
        for p in (pa, pb):
            p["opacities"].data[:40] = -10.0
        dead = torch.sigmoid(pa["opacities"].flatten()) <= 0.005
        torch.manual_seed(11)
        if op == "relocate":
            relocate(pa, oa, {}, dead, b, 0.005)
        elif op == "sample_add":
            sample_add(pa, oa, {}, 30, b, 0.005)
        else:
            inject_noise_to_position(pa, oa, {}, scaler=0.5)
        torch.manual_seed(11)
        if op == "relocate":
            relocate_torch(pb, ob, {}, dead, b, 0.005)
        elif op == "sample_add":
            sample_add_torch(pb, ob, {}, 30, b, 0.005)
        else:
            inject_noise_to_position_torch(pb, ob, {}, scaler=0.5)
        for k in pa.keys():
            assert pa[k].shape == pb[k].shape, (op, k)
            assert torch.allclose(pa[k], pb[k], rtol=1e-4, atol=1e-6), (op, k, float((pa[k] - pb[k]).abs().max()))
            sa, sb = oa[k].state[pa[k]], ob[k].state[pb[k]]
            assert torch.allclose(sa["exp_avg"], sb["exp_avg"]) and torch.allclose(sa["exp_avg_sq"], sb["exp_avg_sq"])


@pytest.mark.gpu
def test_strategy_uses_gsplat_on_cuda():
    params, opts = _params(n=100, device="cuda")
    st = PlenociMCMCStrategy(cap_max=200, refine_start_iter=0, refine_every=10, refine_stop_iter=100)
    st.step_post_backward(params, opts, st.initialize_state(), step=10, info={}, lr=1e-4)
    assert st.last_backend == "gsplat-cuda" and params["means"].shape[0] == 105
