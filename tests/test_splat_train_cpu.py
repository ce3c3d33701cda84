"""End-to-end CPU training of plenoci-splat on a tiny generated scene (compiled CPU renderer, MCMC torch ops).

One training run (module fixture, ~1 min on 2 cores, classical masks) serves all tests here: held-out PSNR, instance ids against
ground truth (ARI on rendered instance maps), checkpoint contents and loading through our API, the viewer's load
path (nerfstudio eval_setup) and resuming.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest
import torch

pytestmark = pytest.mark.slow

STEPS = 400


def _trainer_config(cap: Path, out: Path, steps: int):
    from plenoci_ns.splat.config import tiny_trainer_config

    # classical graph-based segmentation of the training images: no weights, no ground truth (not an oracle);
    # the capture's instance_path maps are only used below to score the result
    # the compiled CPU backend (tests/test_render_cpu.py checks it against the reference, training included)
    return tiny_trainer_config(cap, out, steps, device="cpu", renderer="cpu")


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    torch.set_num_threads(2)
    from plenoci_ns.splat.synthetic import write_box_capture

    root = tmp_path_factory.mktemp("splat_cpu")
    cap = root / "pair" / "before"
    write_box_capture(cap, n_views=20, width=64, height=48)
    cfg = _trainer_config(cap, root / "outputs", STEPS)
    cfg.set_timestamp()
    cfg.save_config()
    trainer = cfg.setup(local_rank=0, world_size=1)
    trainer.setup()
    t0, c0 = time.time(), time.process_time()
    trainer.train()
    seconds, cpu = time.time() - t0, time.process_time() - c0
    print(f"\nplenoci-splat CPU training: {STEPS} steps in {seconds:.1f} s wall, {cpu:.1f} s CPU (2 threads)")
    return {"cap": cap, "run": cfg.get_base_dir(), "cfg": cfg, "seconds": seconds, "cpu": cpu, "root": root,
            "trainer": trainer}


def _test_cameras(cap: Path, record):
    from plenoci_ns.render import Camera

    meta = json.loads((cap / "transforms.json").read_text())
    T = torch.cat([torch.tensor(record["transform"]), torch.tensor([[0, 0, 0, 1.0]])])
    for fr in meta["frames"]:
        if fr["file_path"] not in meta["test_filenames"]:
            continue
        c2w = T @ torch.tensor(fr["transform_matrix"])
        c2w[:3, 3] *= record["scale"]
        yield fr, Camera(c2w=c2w, fx=meta["fl_x"], fy=meta["fl_y"], cx=meta["cx"], cy=meta["cy"],
                         width=meta["w"], height=meta["h"])


def _ckpt(run: Path):
    return sorted((run / "nerfstudio_models").glob("step-*.ckpt"))[-1]


def test_training_time_budget(trained):
    # Budget: 5 minutes on 2 cores. Alone on 2 cores the run takes ~1-1.5 min wall. When other jobs share the
    # machine the wall time grows, so the run also passes on CPU time (5 min x 2 cores = 600 CPU-s).
    wall, cpu = trained["seconds"], trained["cpu"]
    assert wall < 300 or cpu < 600, f"CPU training took {wall:.0f} s wall and {cpu:.0f} CPU-s (budget 300 s / 600 CPU-s)"


def test_checkpoint_contents_and_metadata(trained):
    ck = torch.load(_ckpt(trained["run"]), map_location="cpu", weights_only=False)
    state = ck["pipeline"]
    n = state["_model.gauss_params.means"].shape[0]
    assert state["_model.gauss_params.instance_features"].shape == (n, 8)
    ids = state["_model.instance_ids"]
    assert ids.shape == (n,) and ids.dtype == torch.int64 and int(ids.min()) >= 0
    meta = ck["plenoci"]
    assert meta["masks"]["source"] == "classical" and meta["masks"]["oracle"] is False and "oracle" not in meta
    assert Path(meta["masks"]["cache"]).is_dir()
    assert meta["renderer"] == "cpu-compiled" and meta["mcmc_backend"] == "torch"
    assert meta["renderer_build_failures"] == {}
    assert meta["scale_eps"] == pytest.approx(1e-3)
    wf = meta["world_frame"]
    assert wf["world_frame"] == "pair" and wf["one_frame"] is True
    assert wf["reference"].endswith("before/transforms.json")
    assert json.loads((trained["run"] / "plenoci_world_frame.json").read_text()) == wf
    assert meta["num_instances"] == int(ids.max()) + 1


def test_heldout_psnr_and_instance_ari(trained):
    import cv2
    from sklearn.metrics import adjusted_rand_score

    from plenoci_ns.render import Gaussians, render

    g = Gaussians.from_nerfstudio_checkpoint(trained["run"])
    assert g.features is not None and g.instance_ids is not None
    ck = torch.load(_ckpt(trained["run"]), map_location="cpu", weights_only=False)
    psnrs, aris = [], []
    for fr, cam in _test_cameras(trained["cap"], ck["plenoci"]["world_frame"]):
        with torch.no_grad():
            r = render(g, cam, backend="torch", scale_eps=1e-3)
        gt = cv2.cvtColor(cv2.imread(str(trained["cap"] / fr["file_path"])), cv2.COLOR_BGR2RGB) / 255.0
        mse = float(((r["rgb"].clamp(0, 1).numpy() - gt) ** 2).mean())
        psnrs.append(-10 * np.log10(mse))
        gt_ids = cv2.imread(str(trained["cap"] / fr["instance_path"]), cv2.IMREAD_UNCHANGED).astype(np.int64) - 1
        dom = r["dominant_id"]
        pred = torch.where(dom >= 0, g.instance_ids[dom.clamp(min=0)], torch.full_like(dom, -1)).numpy()
        ok = (gt_ids >= 0) & (pred >= 0)
        aris.append(adjusted_rand_score(gt_ids[ok], pred[ok]))
    print(f"\nheld-out PSNR {np.round(psnrs, 2)} mean {np.mean(psnrs):.2f} dB; "
          f"ARI {np.round(aris, 3)} mean {np.mean(aris):.3f}")
    assert len(psnrs) == 4
    assert np.mean(psnrs) >= 25.0
    assert np.mean(aris) >= 0.8


def test_mask_affinity_clustering_same_from_trainer_and_saved_run(trained):
    """clustering.merge_by_masks: the trainer's path (its cached training masks) and the saved-run path
    (`run_mask_views`, the capture's mask cache; what bench_instances / recluster_runs use) give the same ids, and
    they still follow the boxes (ARI on the held-out views' ground-truth maps)."""
    from dataclasses import replace

    from sklearn.metrics import adjusted_rand_score

    from plenoci_ns.eval.instances import recluster_run
    from plenoci_ns.render import Gaussians, render

    import cv2

    trainer = trained["trainer"]
    model = trainer._model()
    saved_cfg = model.config.clustering
    assert saved_cfg.merge_by_masks  # the default
    model.config.clustering = replace(saved_cfg, merge_by_masks=False)
    try:
        assert trainer._mask_views(model) is None  # off: no views rendered
    finally:
        model.config.clustering = saved_cfg
    views = trainer._mask_views(model)
    assert views is not None and len(views) == len(trainer.pipeline.datamanager.cached_train)
    ids_trainer = model.cluster_instances(views=views).cpu()
    g = Gaussians.from_nerfstudio_checkpoint(trained["run"])
    assert torch.equal(g.instance_ids.cpu(), ids_trainer)  # what the checkpoint holds: clustered with the masks
    ids_run = recluster_run(g, trained["cfg"], saved_cfg)  # the saved-run path: the run's own views and masks vote
    assert (ids_run == ids_trainer).float().mean() > 0.99
    ck = torch.load(_ckpt(trained["run"]), map_location="cpu", weights_only=False)
    aris = []
    for fr, cam in _test_cameras(trained["cap"], ck["plenoci"]["world_frame"]):
        with torch.no_grad():
            dom = render(g, cam, backend="torch", scale_eps=1e-3)["dominant_id"]
        gt_ids = cv2.imread(str(trained["cap"] / fr["instance_path"]), cv2.IMREAD_UNCHANGED).astype(np.int64) - 1
        pred = torch.where(dom >= 0, ids_run[dom.clamp(min=0)], torch.full_like(dom, -1)).numpy()
        ok = (gt_ids >= 0) & (pred >= 0)
        aris.append(adjusted_rand_score(gt_ids[ok], pred[ok]))
    print(f"\nmerge_by_masks: ARI {np.round(aris, 3)} mean {np.mean(aris):.3f}")
    assert np.mean(aris) >= 0.8


def test_viewer_load_path_outputs(trained, monkeypatch):
    """What ns-viewer does: eval_setup(config.yml) then get_outputs_for_camera; our wrapper makes loading work."""
    from plenoci_ns.scripts.viewer import allow_nerfstudio_checkpoints

    with allow_nerfstudio_checkpoints():
        from nerfstudio.utils.eval_utils import eval_setup

        _, pipeline, _, _ = eval_setup(trained["run"] / "config.yml", test_mode="inference")
    model = pipeline.model
    cam = pipeline.datamanager.train_dataset.cameras[0:1]
    out = model.get_outputs_for_camera(cam)
    H, W = int(cam.height), int(cam.width)
    assert out["rgb"].shape == (H, W, 3)
    assert out["depth"].shape == (H, W, 1) and out["accumulation"].shape == (H, W, 1)
    assert out["instance"].shape == (H, W, 3) and out["instance_features"].shape == (H, W, 3)
    for k in ("rgb", "instance", "instance_features"):
        assert float(out[k].min()) >= 0.0 and float(out[k].max()) <= 1.0
    # C=2 outputs crash the viewer (dependencies.md): every [H,W,C] output must have C in {1,3} or > 3
    for k, v in out.items():
        if isinstance(v, torch.Tensor) and v.dim() == 3 and k != "background":
            assert v.shape[-1] != 2, k


def test_resume_continues_training(trained):
    run = trained["run"]
    ck = torch.load(_ckpt(run), map_location="cpu", weights_only=False)
    cfg = _trainer_config(trained["cap"], trained["root"] / "outputs_resume", STEPS + 10)
    cfg.load_dir = run / "nerfstudio_models"
    cfg.max_num_iterations = 10
    cfg.set_timestamp()
    trainer = cfg.setup(local_rank=0, world_size=1)
    trainer.setup()
    model = trainer.pipeline.model
    assert trainer._start_step == ck["step"] + 1 and model.step == ck["step"]
    n = ck["pipeline"]["_model.gauss_params.means"].shape[0]
    assert model.num_points == n
    assert torch.equal(model.instance_ids.cpu(), ck["pipeline"]["_model.instance_ids"])
    for name, opt in trainer.optimizers.optimizers.items():
        if name in model.gauss_params:
            assert opt.param_groups[0]["params"][0] is model.gauss_params[name], name
    trainer.train()
    ck2 = torch.load(_ckpt(cfg.get_base_dir()), map_location="cpu", weights_only=False)
    assert ck2["step"] == ck["step"] + 10
    assert torch.isfinite(ck2["pipeline"]["_model.gauss_params.means"]).all()


def test_training_is_deterministic(tmp_path):
    """Same capture, config and seed: identical checkpoints (MCMC relocation/add/noise and the instance loss
    included). Single-threaded: with several threads PyTorch's CPU reductions (and the reference renderer's
    backward) accumulate in a varying order (differences of ~1e-4 after 30 steps)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    from plenoci_ns.splat.synthetic import write_box_capture

    cap = tmp_path / "pair" / "before"
    write_box_capture(cap, n_views=10, width=32, height=24)
    states = []
    for run in range(2):
        cfg = _trainer_config(cap, tmp_path / f"out{run}", 30)
        m = cfg.pipeline.model
        m.refine_every, m.refine_start_iter, m.refine_stop_iter, m.instance_warmup = 10, 5, 25, 10
        cfg.set_timestamp()
        trainer = cfg.setup(local_rank=0, world_size=1)
        trainer.setup()
        trainer.train()
        states.append(torch.load(_ckpt(cfg.get_base_dir()), map_location="cpu", weights_only=False)["pipeline"])
    torch.set_num_threads(threads)
    a, b = states
    assert a.keys() == b.keys()
    assert "_model.instance_ids" in a and a["_model.gauss_params.means"].shape[0] > 0
    for k in a:
        if isinstance(a[k], torch.Tensor):
            assert torch.equal(a[k], b[k]), k
