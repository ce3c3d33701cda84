"""The model's two renderers (gsplat 3DGUT on CUDA, reference on any device) give the same images; viewer outputs;
scale epsilon; a short GPU training run through nerfstudio's trainer."""

from __future__ import annotations


import numpy as np
import pytest
import torch


def _model(device: str, renderer: str, scene=None, **cfg):
    from nerfstudio.data.scene_box import SceneBox

    from plenoci_ns.splat.model import PlenociSplatModelConfig
    from plenoci_ns.splat.synthetic import box_scene

    scene = scene or box_scene(plane_cells=10, box_cells=3)
    p = scene.params
    n = p["means"].shape[0]
    conf = PlenociSplatModelConfig(renderer=renderer, sh_degree=1, background_color="black", num_downscales=0,
                                   **cfg)
    model = conf.setup(scene_box=SceneBox(torch.tensor([[-1.0] * 3, [1.0] * 3])), num_train_data=1, metadata={},
                       seed_points=(p["means"].clone(), torch.full((n, 3), 128, dtype=torch.uint8)))
    for k in ("means", "quats", "scales", "opacities", "features_dc", "features_rest"):
        model.gauss_params[k] = torch.nn.Parameter(p[k].clone())
    g = torch.Generator().manual_seed(0)
    model.gauss_params["instance_features"] = torch.nn.Parameter(
        torch.nn.functional.one_hot(scene.instance, 8).float() + 0.01 * torch.randn(n, 8, generator=g))
    model.instance_ids = scene.instance.clone()
    model._ids_valid_for = n
    model.to(device)
    model.eval()
    return model, scene


def _camera(device: str, w=64, h=48):
    from nerfstudio.cameras.cameras import Cameras

    from plenoci_ns.splat.synthetic import ring_cameras

    c = ring_cameras(5, w, h)[2]
    return Cameras(camera_to_worlds=c.c2w[None, :3, :4].float(), fx=c.fx, fy=c.fy, cx=c.cx, cy=c.cy,
                   width=w, height=h).to(device)


def test_reference_outputs_for_viewer_cpu():
    model, scene = _model("cpu", "reference")
    out = model.get_outputs_for_camera(_camera("cpu"))
    assert out["rgb"].shape == (48, 64, 3) and out["accumulation"].shape == (48, 64, 1)
    assert out["depth"].shape == (48, 64, 1) and out["instance"].shape == (48, 64, 3)
    assert out["instance_features"].shape == (48, 64, 3)
    assert float(out["accumulation"].mean()) > 0.3
    assert model._renderer_used == "reference-torch"
    # the instance view shows one colour per ground-truth instance: as many distinct colours as visible instances
    cols = {tuple(np.round(c, 4)) for c in out["instance"].reshape(-1, 3).numpy() if c.sum() > 0}
    assert 3 <= len(cols) <= 4


@pytest.mark.parametrize("renderer", ["cpu", "auto"])
def test_compiled_cpu_renderer_matches_reference_in_the_model(renderer):
    """renderer='cpu' (and 'auto' on CPU) renders through the compiled backend: same outputs as the reference."""
    ref, _ = _model("cpu", "reference")
    model, _ = _model("cpu", renderer)
    a = model.get_outputs_for_camera(_camera("cpu"))
    b = ref.get_outputs_for_camera(_camera("cpu"))
    assert model._renderer_used == "cpu-compiled" and ref._renderer_used == "reference-torch"
    for k in ("rgb", "accumulation", "instance", "instance_features_raw"):  # (the feature colours' PCA sign is free)
        assert float((a[k] - b[k]).abs().max()) <= 1e-5, k
    # depth = accumulated depth / alpha: float32 rounding of alpha grows where alpha is small
    assert float((a["depth"] - b["depth"]).abs().max()) <= 1e-5 * float(b["depth"].abs().max()) * 10


def test_scale_epsilon_reaches_the_renderer():
    m0, _ = _model("cpu", "reference", scale_eps=0.0)
    m1, _ = _model("cpu", "reference", scale_eps=1e-3)
    m2, _ = _model("cpu", "reference", scale_eps=5e-2)
    cam = _camera("cpu")
    a0, a1, a2 = (m.get_outputs_for_camera(cam)["rgb"] for m in (m0, m1, m2))
    d01, d02 = float((a0 - a1).abs().mean()), float((a0 - a2).abs().mean())
    assert 0 < d01 < d02  # 1e-3 changes the image a little, a large epsilon a lot


def test_gsplat_renderer_needs_cuda_message():
    if torch.cuda.is_available():
        pytest.skip("CUDA present")
    model, _ = _model("cpu", "gsplat")
    with pytest.raises(RuntimeError, match="needs CUDA"):
        model.get_outputs_for_camera(_camera("cpu"))


@pytest.mark.gpu
def test_gsplat_and_reference_agree_on_cuda():
    mg, scene = _model("cuda", "gsplat")
    mr, _ = _model("cuda", "reference", scene=scene)
    cam = _camera("cuda", 96, 72)
    og, orf = mg.get_outputs_for_camera(cam), mr.get_outputs_for_camera(cam)
    assert mg._renderer_used == "gsplat-3dgut-eval3d" and mr._renderer_used == "reference-torch"
    for k, tol in (("rgb", 0.01), ("accumulation", 0.01), ("instance_features", 0.02)):
        d = float((og[k] - orf[k]).abs().mean())
        assert d < tol, (k, d)
    cov = (og["accumulation"][..., 0] > 0.99) & (orf["accumulation"][..., 0] > 0.99)
    rel = ((og["depth"] - orf["depth"]).abs()[..., 0][cov] / orf["depth"][..., 0][cov]).mean()
    assert float(rel) < 0.01


@pytest.mark.gpu
def test_gsplat_gradients_match_reference():
    mg, scene = _model("cuda", "gsplat")
    mr, _ = _model("cuda", "reference", scene=scene)
    cam = _camera("cuda")
    grads = []
    for m in (mg, mr):
        m.train()
        m.step = 0
        out = m.get_outputs(cam)
        out["rgb"].sum().backward()
        grads.append({k: m.gauss_params[k].grad.clone() for k in ("features_dc", "opacities")})
    for k in ("features_dc", "opacities"):
        a, b = grads[0][k], grads[1][k]
        cos = torch.nn.functional.cosine_similarity(a.flatten(), b.flatten(), dim=0)
        assert float(cos) > 0.98, (k, float(cos))


@pytest.mark.gpu
def test_short_gpu_training_through_trainer(tmp_path):
    from plenoci_ns.splat.config import plenoci_trainer_config
    from plenoci_ns.splat.synthetic import write_box_capture

    cap = tmp_path / "pair" / "before"
    write_box_capture(cap, n_views=20, width=128, height=96, device="cuda")  # GT rendered by gsplat
    cfg = plenoci_trainer_config(max_steps=600)
    cfg.machine.device_type = "cuda"
    cfg.vis = "tensorboard"
    cfg.output_dir = tmp_path / "out"
    cfg.data = cap
    cfg.pipeline.datamanager.data = cap
    cfg.steps_per_eval_image = cfg.steps_per_eval_all_images = 0
    cfg.steps_per_save = 10**9
    m = cfg.pipeline.model
    m.num_downscales, m.background_color, m.sh_degree = 0, "black", 1
    m.refine_every, m.refine_start_iter, m.refine_stop_iter, m.cap_max = 50, 100, 500, 5000
    m.instance_warmup = 200
    cfg.pipeline.datamanager.masks.source = "classical"
    cfg.set_timestamp()
    cfg.save_config()
    trainer = cfg.setup(local_rank=0, world_size=1)
    trainer.setup()
    trainer.train()
    ck = torch.load(sorted((cfg.get_base_dir() / "nerfstudio_models").glob("*.ckpt"))[-1], weights_only=False)
    meta = ck["plenoci"]
    assert meta["renderer"] == "gsplat-3dgut-eval3d" and meta["mcmc_backend"] == "gsplat-cuda"
    assert meta["masks"]["source"] == "classical" and meta["masks"]["oracle"] is False
    assert ck["pipeline"]["_model.instance_ids"].shape[0] == ck["pipeline"]["_model.gauss_params.means"].shape[0]
    model = trainer.pipeline.model
    model.eval()
    ps = []
    for camera, batch in trainer.pipeline.datamanager.fixed_indices_eval_dataloader:
        out = model.get_outputs_for_camera(camera)
        gt = batch["image"].float().to(out["rgb"].device) / 255.0
        ps.append(float(-10 * torch.log10(((out["rgb"] - gt[..., :3]) ** 2).mean())))
    print("GPU short training PSNR", np.round(ps, 2))
    assert np.mean(ps) > 22.0
