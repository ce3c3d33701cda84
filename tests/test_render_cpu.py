"""The compiled CPU backend (``backend="cpu"``, kernels/cpu/) against the PyTorch reference (the oracle).

Forward: every output on random scenes (several seeds, SH degrees 0-3, feature channels, a background, both
cullings, Gaussians near the camera and large ones reaching the camera plane), float64 (agreement to rounding) and
float32 (within the reference's own float32 error). Backward: gradients of a random linear function of every
differentiable output w.r.t. every Gaussian parameter, against autograd through the reference. Then `auto`'s choice
and its reporting of build failures, and one short plenoci-splat training run on each backend.

No skip: without a C++ compiler these tests fail, with the error naming the package to install.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import warnings

import numpy as np
import pytest
import torch

import scenes as S
from plenoci_ns.render import Gaussians, render
from plenoci_ns.render import _build, api
from plenoci_ns.render import cpu as cpu_backend

PARAMS = ("means", "quats", "scales", "opacities", "features_dc", "features_rest", "features")
OUTPUTS = ("rgb", "alpha", "depth", "depth_z", "dominant_weight", "features", "dL", "tangent_basis")


def _scene(seed: int, deg: int, dtype, n: int = 260, feats: int = 5) -> Gaussians:
    """Random Gaussians plus a few near the camera and a few large ones (ellipsoids reaching the camera plane)."""
    g = S.random_scene(n, sh_degree=deg, seed=seed, dtype=dtype, opacity_range=(-2.0, 5.0), with_features=feats)
    cam = _camera(seed, dtype)
    gen = torch.Generator().manual_seed(seed + 1000)
    k = 12
    o, fwd = cam.origin, -cam.c2w[:3, 2]
    near = o + fwd * (0.05 + 0.4 * torch.rand(k, 1, generator=gen, dtype=dtype)) + \
        0.1 * torch.randn(k, 3, generator=gen, dtype=dtype)
    big = 0.8 * (torch.rand(k, 3, generator=gen, dtype=dtype) * 2 - 1)
    means = torch.cat([g.means, near, big])
    extra_scales = torch.cat([torch.rand(k, 3, generator=gen, dtype=dtype) * 2 - 4.5,  # small, close
                              torch.rand(k, 3, generator=gen, dtype=dtype) * 1.0 - 0.7])  # large
    m = 2 * k
    K = g.features_rest.shape[1]
    return Gaussians(
        means, torch.cat([g.quats, torch.randn(m, 4, generator=gen, dtype=dtype)]),
        torch.cat([g.scales, extra_scales]),
        torch.cat([g.opacities, torch.rand(m, 1, generator=gen, dtype=dtype) * 4 - 2]),
        torch.cat([g.features_dc, torch.randn(m, 3, generator=gen, dtype=dtype) * 0.8]),
        torch.cat([g.features_rest, torch.randn(m, K, 3, generator=gen, dtype=dtype) * 0.3]),
        features=torch.cat([g.features, torch.randn(m, feats, generator=gen, dtype=dtype)]))


def _camera(seed: int, dtype):
    return S.orbit_camera(0.7 * seed, width=44, height_px=36, dtype=dtype)


def _render(g, cam, backend, culling="exact", **kw):
    bg = torch.tensor([0.1, 0.2, 0.3], dtype=g.dtype)
    return render(g, cam, derivatives=True, features=True, backend=backend, background=bg, culling=culling, **kw)


CASES = [(0, 0, "exact"), (1, 1, "gsplat"), (2, 2, "exact"), (3, 3, "exact"), (4, 3, "gsplat")]


def test_no_compiler_error_names_the_package(monkeypatch):
    monkeypatch.setenv("CXX", "no-such-compiler-plenoci")
    with pytest.raises(_build.BuildError, match=r"apt-get install g\+\+"):
        _build.require_cxx()


def test_require_ninja_prefers_the_interpreters_own(monkeypatch, tmp_path):
    """Another ninja first on PATH (e.g. /usr/bin/ninja, when the venv's python runs without the venv activated)
    loses to the interpreter's own: two ninja versions cannot read each other's build log, and alternating them
    recompiled the CPU renderer in every fresh process. The version returned names the build folder."""
    import os
    import shutil
    import sys

    own = os.path.join(os.path.dirname(sys.executable), "ninja")
    if not os.path.exists(own):
        pytest.skip("no ninja next to the interpreter (the pip package is a dependency; here it is on PATH only)")
    other = tmp_path / "ninja"
    other.write_text("#!/bin/sh\necho 0.0.1\n")
    other.chmod(0o755)
    monkeypatch.setenv("PATH", f"{tmp_path}{os.pathsep}{os.environ.get('PATH', '')}")
    assert shutil.which("ninja") == str(other)
    version = _build.require_ninja()
    assert shutil.which("ninja") == own
    assert version and version != "0.0.1"


def test_extension_builds():
    """The backend builds here (CI has g++): a failure here is the compiler's error, not a skip."""
    err = cpu_backend.build_error()
    assert err is None, f"the CPU backend does not build: {err}"


@pytest.mark.parametrize("seed,deg,culling", CASES)
def test_forward_matches_reference_float64(seed, deg, culling):
    g, cam = _scene(seed, deg, torch.float64), _camera(seed, torch.float64)
    a, b = _render(g, cam, "cpu", culling), _render(g, cam, "torch", culling)
    assert set(a) == set(b)
    assert float(b["n_contrib"].float().mean()) > 3  # a scene with overlap, not an empty image
    assert torch.equal(a["n_contrib"], b["n_contrib"])
    assert torch.equal(a["dominant_id"], b["dominant_id"])
    for k in OUTPUTS:
        assert a[k].shape == b[k].shape and a[k].dtype == b[k].dtype, k
        err = float((a[k] - b[k]).abs().max())
        assert err <= 1e-10, (k, err)


@pytest.mark.parametrize("seed,deg,culling", CASES)
def test_forward_matches_reference_float32(seed, deg, culling):
    """float32 agreement: 1e-5 absolute on bounded outputs; depth and dL (values up to ~40) 1e-5 of their maximum,
    and no worse than the reference's own float32 error against float64."""
    g, cam = _scene(seed, deg, torch.float32), _camera(seed, torch.float32)
    a, b = _render(g, cam, "cpu", culling), _render(g, cam, "torch", culling)
    r64 = _render(g.to(dtype=torch.float64), cam.to(dtype=torch.float64), "torch", culling)
    assert torch.equal(a["n_contrib"], b["n_contrib"])
    assert torch.equal(a["dominant_id"], b["dominant_id"])
    for k in OUTPUTS:
        assert a[k].dtype == torch.float32, k
        err = float((a[k] - b[k]).abs().max())
        scale = 1.0 if k in ("rgb", "alpha", "dominant_weight", "features", "tangent_basis") else \
            max(1.0, float(b[k].abs().max()))
        assert err <= 1e-5 * scale, (k, err, scale)
        own = float((b[k].double() - r64[k]).abs().max())
        ours = float((a[k].double() - r64[k]).abs().max())
        assert ours <= 2 * own + 1e-6, (k, ours, own)


@pytest.mark.parametrize("deg", [0, 1, 3])
def test_prepare_matches_reference_pre_pass(deg):
    """The C++ pre-pass (kernels/cpu/prepare.cpp) against intersect.prepare_view, float64: same rows in the same
    order, every output to rounding, and the gradients of a random linear function of (M, gro, opacity, colours, z)
    w.r.t. every Gaussian parameter against autograd through the PyTorch ops."""
    from plenoci_ns.render.intersect import prepare_view

    g0, cam = _scene(deg, deg, torch.float64), _camera(deg, torch.float64)
    ps = {k: getattr(g0, k).detach().clone().requires_grad_(True) for k in PARAMS[:6]}
    qs = {k: v.detach().clone().requires_grad_(True) for k, v in ps.items()}
    a = cpu_backend.prepare_view_cpu(Gaussians(**ps), cam, with_color_grad=True, scale_eps=1e-3)
    b = prepare_view(Gaussians(**qs), cam, with_color_grad=True, scale_eps=1e-3)
    assert torch.equal(a.ids, b.ids) and a.ids.numel() > 100
    for k in ("means", "M", "RS", "opacity", "colors", "dc_do", "gro", "z"):
        err = float((getattr(a, k) - getattr(b, k)).abs().max())
        assert err <= 1e-12 * max(1.0, float(getattr(b, k).abs().max())), (k, err)
    gen = torch.Generator().manual_seed(deg + 11)
    w = {k: torch.randn(getattr(b, k).shape, generator=gen, dtype=torch.float64) for k in ("M", "gro", "opacity", "colors", "z")}
    sum((getattr(a, k) * v).sum() for k, v in w.items()).backward()
    sum((getattr(b, k) * v).sum() for k, v in w.items()).backward()
    for k in ps:
        if deg == 0 and k == "features_rest":
            continue
        ref = qs[k].grad
        assert float(ref.norm()) > 0, k
        assert float((ps[k].grad - ref).norm() / ref.norm()) <= 1e-10, k


@pytest.mark.parametrize("seed,dtype", [(0, torch.float64), (1, torch.float64), (2, torch.float32), (3, torch.float64)])
@pytest.mark.parametrize("culling", ["exact", "gsplat"])
def test_tile_lists_match_reference(seed, dtype, culling):
    """The C++ tile lists and pixel ranges (kernels/cpu/tiles.cpp) against intersect.tile_lists /
    ellipsoid_pixel_ranges on random scenes with near-camera and large Gaussians: identical lists (same rows in the
    same order) and identical ranges and onscreen masks (float64, and float32 where the reference computes in
    float32 and the C++ in float64: only a range end exactly at a rounding boundary could differ)."""
    from plenoci_ns.render.intersect import ellipsoid_pixel_ranges, prepare_view, tile_lists

    g, cam = _scene(seed, 1, dtype, n=600), S.orbit_camera(0.7 * seed, width=83, height_px=61, dtype=dtype)
    prep = prepare_view(g, cam)
    a, b = cpu_backend.tile_lists_cpu(prep, cam, culling), tile_lists(prep, cam, culling=culling)
    assert b.flatten_ids.numel() > 1000
    assert (a.tiles_x, a.tiles_y) == (b.tiles_x, b.tiles_y)
    assert torch.equal(a.tile_offsets, b.tile_offsets) and torch.equal(a.flatten_ids, b.flatten_ids)
    j0, j1, i0, i1, on = ellipsoid_pixel_ranges(prep, cam)
    assert torch.equal(a.pixel_ranges, torch.stack([j0, j1, i0, i1], -1).to(torch.int32))
    on_cpu = cpu_backend._extension().ellipsoid_ranges(prep.means, prep.RS.contiguous(), prep.opacity, cam.origin,
                                                       cam.rotation_cv(), cam.fx, cam.fy, cam.cx, cam.cy,
                                                       cam.width, cam.height)[1]
    assert torch.equal(on_cpu, on) and 0 < int(on.sum()) < on.numel()


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_view_rows_match_reference(dtype):
    """The C++ selection and stable depth sort (cpu.view_rows_cpu, a radix sort) against intersect.view_rows:
    identical ids in identical order, with repeated depths (ties in id order), -0.0 and +0.0, depths and opacities
    exactly at the thresholds, negative depths (near_plane < 0)."""
    from plenoci_ns.render.intersect import view_rows

    g = S.random_scene(3000, sh_degree=0, seed=4, dtype=dtype, opacity_range=(-7.0, 3.0))
    gen = torch.Generator().manual_seed(5)
    z = torch.randn(3000, generator=gen, dtype=dtype)
    z[::7] = z[3::7].clone()  # ties
    z[1::50], z[2::50], z[3::50] = 0.0, -0.0, 0.01
    logit_at = float(torch.logit(torch.tensor(1.0 / 255.0, dtype=dtype)))
    g.opacities.data[5::40] = logit_at
    for near in (0.01, 0.0, -0.5):
        a, b = cpu_backend.view_rows_cpu(g, z, near), view_rows(g, z, near)
        assert b.numel() > 500 and torch.equal(a, b), near


def _grads(g0: Gaussians, cam, backend, weights, culling):
    ps = {k: getattr(g0, k).detach().clone().requires_grad_(True) for k in PARAMS}
    bg = torch.tensor([0.1, 0.2, 0.3], dtype=g0.dtype, requires_grad=True)
    out = render(Gaussians(**ps), cam, features=True, backend=backend, background=bg, culling=culling,
                 scale_eps=1e-3)
    loss = sum((out[k] * w).sum() for k, w in weights.items())
    loss.backward()
    return {**{k: v.grad for k, v in ps.items()}, "background": bg.grad}


@pytest.mark.parametrize("dtype,tol", [(torch.float64, 1e-9), (torch.float32, 1e-4)])
@pytest.mark.parametrize("seed,deg,culling", CASES[:4])
def test_gradients_match_reference_autograd(seed, deg, culling, dtype, tol):
    g, cam = _scene(seed, deg, dtype), _camera(seed, dtype)
    gen = torch.Generator().manual_seed(seed + 7)
    H, W = cam.height, cam.width
    weights = {k: torch.randn(shape, generator=gen, dtype=dtype) for k, shape in
               [("rgb", (H, W, 3)), ("alpha", (H, W, 1)), ("depth", (H, W, 1)), ("depth_z", (H, W, 1)),
                ("features", (H, W, 5))]}
    ga, gb = _grads(g, cam, "cpu", weights, culling), _grads(g, cam, "torch", weights, culling)
    for k in gb:
        if deg == 0 and k == "features_rest":
            continue  # no coefficients
        ref = gb[k]
        assert float(ref.norm()) > 0, k
        rel = float((ga[k] - ref).norm() / ref.norm())
        assert rel <= tol, (k, rel)


def test_backward_is_deterministic():
    g, cam = _scene(5, 2, torch.float32), _camera(5, torch.float32)
    weights = {"rgb": torch.randn(cam.height, cam.width, 3, generator=torch.Generator().manual_seed(0))}
    a, b = _grads(g, cam, "cpu", weights, "exact"), _grads(g, cam, "cpu", weights, "exact")
    for k in a:
        assert torch.equal(a[k], b[k]), k


def test_kept_buffers_are_released_and_rebuilt():
    # forward with pair saving + backward keep per-thread buffers between calls; release_buffers frees them all,
    # and a render after it allocates them again with the same result
    g, cam = _scene(6, 1, torch.float32), _camera(6, torch.float32)
    weights = {"rgb": torch.randn(cam.height, cam.width, 3, generator=torch.Generator().manual_seed(1))}
    a = _grads(g, cam, "cpu", weights, "exact")
    kept = cpu_backend.kept_buffer_bytes()
    assert kept > 0
    assert cpu_backend.release_buffers() == kept
    assert cpu_backend.kept_buffer_bytes() == 0 and cpu_backend.release_buffers() == 0
    b = _grads(g, cam, "cpu", weights, "exact")
    assert cpu_backend.kept_buffer_bytes() > 0  # (capacities follow vector growth: not always the same bytes)
    for k in a:
        assert torch.equal(a[k], b[k]), k


def test_errors_for_wrong_inputs():
    g, cam = _scene(0, 0, torch.float32), _camera(0, torch.float32)
    with pytest.raises(ValueError, match="float32 or float64"):
        render(g.to(dtype=torch.float16), cam, backend="cpu")
    with pytest.raises(ValueError, match="backend must be one of"):
        render(g, cam, backend="cpp")


def test_auto_picks_cpu_and_records_it():
    g, cam = _scene(6, 1, torch.float32), _camera(6, torch.float32)
    before = api.backends_used().get("cpu", 0)
    a = render(g, cam, backend="auto")
    b = render(g, cam, backend="cpu")
    assert api.resolve_backend(g, "auto") == "cpu"
    assert api.backends_used()["cpu"] == before + 2
    assert torch.equal(a["rgb"], b["rgb"])


def test_auto_reports_a_failed_build_once(monkeypatch):
    """A failing build is never hidden: backend='cpu' raises it; 'auto' warns once with the compiler's error and the
    fix, renders with the reference, and build_failures() keeps the message for the reports."""
    boom = RuntimeError("Error building extension 'plenoci_cpu_render': render_fwd.cpp:12: error: 'foo' was not "
                        "declared in this scope")
    monkeypatch.setattr(cpu_backend, "build_error", lambda: boom)
    monkeypatch.setattr(cpu_backend, "_extension", lambda: (_ for _ in ()).throw(boom))
    monkeypatch.setattr(_build, "_FAILURES", {})
    g, cam = _scene(7, 0, torch.float32), _camera(7, torch.float32)
    with pytest.raises(RuntimeError, match="not declared"):
        render(g, cam, backend="cpu")
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        out = render(g, cam, backend="auto")
        render(g, cam, backend="auto")
    msgs = [str(w.message) for w in rec if "could not be built" in str(w.message)]
    assert len(msgs) == 1
    assert "not declared in this scope" in msgs[0] and "apt-get install g++" in msgs[0]
    assert "cpu" in _build.build_failures()
    ref = render(g, cam, backend="torch")
    assert torch.equal(out["rgb"], ref["rgb"])


# ------------------------------------------------------------------------------------------ training
STEPS = 100


def _train(cap, out, renderer):
    from plenoci_ns.splat.config import tiny_trainer_config

    cfg = tiny_trainer_config(cap, out, STEPS, device="cpu", renderer=renderer)
    m = cfg.pipeline.model
    m.instance_warmup = 10**6  # photometric training only: the comparison is about the renderer
    m.refine_start_iter, m.refine_every = 30, 25  # MCMC relocation/adding inside the short run
    cfg.set_timestamp()
    cfg.save_config()
    trainer = cfg.setup(local_rank=0, world_size=1)
    trainer.setup()
    trainer.train()
    return cfg.get_base_dir()


def _heldout_psnr(cap, run):
    import cv2

    from plenoci_ns.render import Camera

    g = Gaussians.from_nerfstudio_checkpoint(run)
    ck = torch.load(sorted((run / "nerfstudio_models").glob("step-*.ckpt"))[-1], map_location="cpu",
                    weights_only=False)
    record = ck["plenoci"]["world_frame"]
    meta = json.loads((cap / "transforms.json").read_text())
    T = torch.cat([torch.tensor(record["transform"]), torch.tensor([[0, 0, 0, 1.0]])])
    psnrs = []
    for fr in meta["frames"]:
        if fr["file_path"] not in meta["test_filenames"]:
            continue
        c2w = T @ torch.tensor(fr["transform_matrix"])
        c2w[:3, 3] *= record["scale"]
        cam = Camera(c2w=c2w, fx=meta["fl_x"], fy=meta["fl_y"], cx=meta["cx"], cy=meta["cy"], width=meta["w"],
                     height=meta["h"])
        with torch.no_grad():
            r = render(g, cam, backend="torch", scale_eps=1e-3)
        gt = cv2.cvtColor(cv2.imread(str(cap / fr["file_path"])), cv2.COLOR_BGR2RGB) / 255.0
        psnrs.append(-10 * np.log10(float(((r["rgb"].clamp(0, 1).numpy() - gt) ** 2).mean())))
    return float(np.mean(psnrs)), ck["plenoci"]


@pytest.mark.slow
def test_training_on_cpu_backend_reaches_reference_psnr(tmp_path):
    """Same capture, config and seed, 100 steps with MCMC: the compiled backend reaches the reference's held-out
    PSNR (the two runs differ only by float rounding, which training amplifies a little)."""
    from plenoci_ns.splat.synthetic import write_box_capture

    torch.set_num_threads(2)
    cap = tmp_path / "pair" / "before"
    write_box_capture(cap, n_views=12, width=40, height=30)
    import time

    t = time.time()
    run_cpu = _train(cap, tmp_path / "out_cpu", "cpu")
    t_cpu = time.time() - t
    t = time.time()
    run_ref = _train(cap, tmp_path / "out_ref", "reference")
    t_ref = time.time() - t
    p_cpu, meta_cpu = _heldout_psnr(cap, run_cpu)
    p_ref, meta_ref = _heldout_psnr(cap, run_ref)
    print(f"\n{STEPS} steps: cpu backend {t_cpu:.1f} s, held-out PSNR {p_cpu:.2f} dB; reference {t_ref:.1f} s, "
          f"{p_ref:.2f} dB")
    assert meta_cpu["renderer"] == "cpu-compiled" and meta_ref["renderer"] == "reference-torch"
    assert meta_cpu["mcmc_backend"] == "torch"
    assert p_ref >= 20.0  # the run learnt the scene at all
    assert p_cpu >= p_ref - 0.5


def _policy_in_subprocess(code: str, env_policy=None) -> str:
    env = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    if env_policy is not None:
        env["OMP_WAIT_POLICY"] = env_policy
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                          check=True).stdout.strip()


def test_omp_wait_policy_passive_when_imported_first():
    # plenoci_ns/__init__.py: PASSIVE before torch starts libgomp; torch imported first cannot be changed, and the
    # CPU renderer's note then says how to set it; a user's own choice is kept
    show = ("import os, torch; torch.set_num_threads(2); import plenoci_ns; from plenoci_ns.render.cpu import "
            "wait_policy_note; print(os.environ.get('OMP_WAIT_POLICY'), '|', plenoci_ns.OMP_WAIT_POLICY, '|', "
            "bool(wait_policy_note()))")
    first = show.replace("import os, torch;", "import os, plenoci_ns, torch;")
    assert _policy_in_subprocess(first) == "PASSIVE | PASSIVE | False"
    late = _policy_in_subprocess(show)
    assert late.startswith("None | default") and late.endswith("| True"), late
    assert _policy_in_subprocess(show, env_policy="active") == "active | ACTIVE | True"
