"""Instance mask sources: classical, folder (oracle flag), SAM plumbing (random tiny SAM), auto, cache."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from plenoci_ns.splat.masks import (
    InstanceMaskConfig,
    MaskSourceError,
    compute_masks,
    masks_to_ids,
    _unit_rgb,
    relabel,
    segment_classical,
    segment_depth_frame,
)


def _image(h=60, w=80):
    img = np.full((h, w, 3), 200, np.uint8)
    img[10:30, 10:35] = (220, 30, 30)
    img[35:55, 45:75] = (30, 60, 220)
    return img


def _write_images(d: Path, n=3):
    (d / "images").mkdir(parents=True)
    paths = []
    for i in range(n):
        p = d / "images" / f"{i:04d}.png"
        cv2.imwrite(str(p), cv2.cvtColor(np.roll(_image(), 3 * i, axis=1), cv2.COLOR_RGB2BGR))
        paths.append(p)
    return paths


def _loader(paths):
    return lambda i: cv2.cvtColor(cv2.imread(str(paths[i])), cv2.COLOR_BGR2RGB)


def _best_segment(seg, sel):
    """The segment of ``seg`` (-1 unlabelled) that covers most of the pixels ``sel``: (share of ``sel`` it covers,
    its purity, its id). Raises where ``sel`` has no labelled pixel."""
    vals, cnt = np.unique(seg[sel & (seg >= 0)], return_counts=True)
    main = vals[cnt.argmax()]
    return cnt.max() / sel.sum(), ((seg == main) & sel).sum() / (seg == main).sum(), main


def _benchmark_frame(name):
    """A benchmark frame kept in tests/data/<name>: (image [H,W,3] uint8 RGB, z-depth [H,W] metres, ground-truth
    instance ids [H,W], pinhole (fx, fy, cx, cy), the folder's intrinsics.json with what the test is about)."""
    import json

    d = Path(__file__).parent / "data" / name
    meta = json.loads((d / "intrinsics.json").read_text())
    img = cv2.cvtColor(cv2.imread(str(d / "image.png")), cv2.COLOR_BGR2RGB)
    z = cv2.imread(str(d / "depth.png"), cv2.IMREAD_UNCHANGED).astype(np.float64) / 1000.0
    gt = cv2.imread(str(d / "instance.png"), cv2.IMREAD_UNCHANGED).astype(np.int64)
    return img, z, gt, (meta["fl_x"], meta["fl_y"], meta["cx"], meta["cy"]), meta


def test_classical_separates_objects_and_is_deterministic():
    img = _image()
    cfg = InstanceMaskConfig(source="classical")
    a = relabel(segment_classical(img, None, cfg))
    b = relabel(segment_classical(img, None, cfg))
    assert np.array_equal(a, b)
    red, blue, bg = a[20, 20], a[45, 60], a[5, 70]
    assert len({red, blue, bg}) == 3
    assert (a[13:27, 13:32] == red).mean() > 0.95 and (a[38:52, 48:72] == blue).mean() > 0.95


def test_classical_uses_depth_when_present():
    img = np.full((40, 40, 3), 128, np.uint8)  # no colour edge at all
    depth = np.full((40, 40), 1000, np.uint16)
    depth[:, 20:] = 3000  # a depth step
    cfg = InstanceMaskConfig(source="classical", classical_depth_weight=1.0)
    no_d = relabel(segment_classical(img, None, cfg))
    with_d = relabel(segment_classical(img, depth, cfg))
    assert np.unique(no_d).size == 1 and with_d[20, 5] != with_d[20, 35]


def test_unit_rgb_scales_by_dtype_and_drops_alpha():
    """The one image conversion of the classical segmenters: uint8 by 255 even when the image is dark (a value test
    would take an all-dark uint8 image for [0,1] floats), floats in [0,1] unchanged, alpha dropped."""
    dark = np.zeros((4, 5, 4), np.uint8)
    dark[..., :3] = 1
    dark[..., 3] = 255
    out = _unit_rgb(dark)
    assert out.shape == (4, 5, 3) and out.dtype == np.float64
    np.testing.assert_allclose(out, 1 / 255)
    np.testing.assert_allclose(_unit_rgb(dark[..., :3]), 1 / 255)  # max 1: still uint8, still divided
    f = np.random.default_rng(0).random((4, 5, 3)).astype(np.float32)
    np.testing.assert_allclose(_unit_rgb(f), f, rtol=1e-7)
    np.testing.assert_allclose(_unit_rgb(f * 255), f, rtol=1e-6)
    img = _image()  # the segmenter gives the same segments for the uint8 image and its [0,1] float copy
    np.testing.assert_array_equal(segment_classical(img, None, InstanceMaskConfig()),
                                  segment_classical(img.astype(np.float64) / 255, None, InstanceMaskConfig()))


def test_relabel_and_paint_order():
    ids = np.array([[5, 5, 9], [9, 9, 7]])
    assert relabel(ids, ignore_value=7).tolist() == [[0, 0, 1], [1, 1, -1]]
    big = np.zeros((4, 4), bool); big[:, :] = True
    small = np.zeros((4, 4), bool); small[1, 1] = True
    out = masks_to_ids([small, big], (4, 4))
    assert out[1, 1] != out[0, 0] and (out >= 0).all()  # the small mask stays on top of the large one


def test_cache_is_reused_and_keyed_by_settings(tmp_path):
    paths = _write_images(tmp_path)
    logs = []
    cfg = InstanceMaskConfig(source="classical")
    a = compute_masks(cfg, tmp_path, paths, _loader(paths), log=logs.append)
    assert a.source == "classical" and not a.oracle and Path(a.cache).is_dir()
    assert any("0 cached + 3 computed" in s for s in logs)
    logs.clear()
    b = compute_masks(cfg, tmp_path, paths, _loader(paths), log=logs.append)
    assert any("3 cached + 0 computed" in s for s in logs)
    assert all(np.array_equal(x, y) for x, y in zip(a.masks, b.masks))
    c = compute_masks(InstanceMaskConfig(source="classical", classical_scale=500.0), tmp_path, paths,
                      _loader(paths), log=logs.append)
    assert c.cache != a.cache


def test_mask_cache_written_by_other_segmentation_code_is_recomputed(tmp_path):
    """The cache key is the settings; a cache whose meta.json records other segmenter code (an upgrade, or an
    algorithm changed under the same settings), or none (caches from before the record), is recomputed, not reused."""
    import json

    paths = _write_images(tmp_path)
    cfg = InstanceMaskConfig(source="classical")
    a = compute_masks(cfg, tmp_path, paths, _loader(paths))
    meta = Path(a.cache) / "meta.json"
    code = json.loads(meta.read_text())["code"]
    assert len(code) == 12
    for stale in ({"code": "0" * 12}, {}):
        d = json.loads(meta.read_text())
        d.pop("code")
        meta.write_text(json.dumps({**d, **stale}))
        for f in Path(a.cache).glob("*.png"):  # what other code would have written: all unlabelled
            cv2.imwrite(str(f), np.zeros(cv2.imread(str(f), cv2.IMREAD_UNCHANGED).shape, np.uint16))
        logs = []
        b = compute_masks(cfg, tmp_path, paths, _loader(paths), log=logs.append)
        assert any("written by other segmentation code" in x for x in logs) and any("0 cached + 3 computed" in x for x in logs)
        assert all(np.array_equal(x, y) for x, y in zip(a.masks, b.masks))
        assert json.loads(meta.read_text())["code"] == code


def test_folder_masks_and_oracle_flag(tmp_path):
    paths = _write_images(tmp_path)
    (tmp_path / "instances").mkdir()
    inst = []
    for p in paths:
        m = np.zeros((60, 80), np.uint8); m[10:30, 10:35] = 1; m[35:55, 45:75] = 2
        q = tmp_path / "instances" / p.name
        cv2.imwrite(str(q), m)
        inst.append(q)
    logs = []
    gt = compute_masks(InstanceMaskConfig(source="folder", folder_ignore_value=0), tmp_path, paths,
                       _loader(paths), instance_paths=inst, log=logs.append)
    assert gt.oracle and any("ORACLE" in s for s in logs) and gt.metadata()["oracle"] is True
    assert set(np.unique(gt.masks[0])) == {-1, 0, 1}
    own = tmp_path / "mymasks"
    own.mkdir()
    for p in paths:
        cv2.imwrite(str(own / p.name), np.full((60, 80), 3, np.uint8))
    mine = compute_masks(InstanceMaskConfig(source="folder", folder=Path("mymasks")), tmp_path, paths,
                         _loader(paths), instance_paths=inst, log=logs.append)
    assert not mine.oracle and set(np.unique(mine.masks[0])) == {0}
    with pytest.raises(MaskSourceError, match="instance_path"):
        compute_masks(InstanceMaskConfig(source="folder"), tmp_path, paths, _loader(paths),
                      instance_paths=[None] * 3, log=logs.append)
    (own / paths[1].name).unlink()
    with pytest.raises(MaskSourceError, match="0001.png"):
        compute_masks(InstanceMaskConfig(source="folder", folder=own), tmp_path, paths, _loader(paths), log=print)


def test_auto_without_weights_says_classical(tmp_path, monkeypatch):
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.setenv("HF_HOME", str(tmp_path / "hf"))
    paths = _write_images(tmp_path)
    logs = []
    ms = compute_masks(InstanceMaskConfig(source="auto", sam_model_id="nobody/no-such-sam"), tmp_path, paths,
                       _loader(paths), log=logs.append)
    assert ms.source == "classical" and ms.reason.startswith("auto -> classical")
    assert any("auto -> classical" in s for s in logs)
    with pytest.raises(MaskSourceError, match="sam-model"):
        compute_masks(InstanceMaskConfig(source="sam", sam_model=tmp_path / "empty"), tmp_path, paths,
                      _loader(paths), log=logs.append)


def _tiny_sam():
    transformers = pytest.importorskip("transformers")
    import torch

    from transformers import SamConfig, SamModel

    vision = dict(hidden_size=32, num_hidden_layers=2, num_attention_heads=2, mlp_dim=64, output_channels=32,
                  image_size=256, patch_size=16, window_size=4, global_attn_indexes=[1], num_pos_feats=16)
    cfg = SamConfig(vision_config=vision,
                    prompt_encoder_config=dict(hidden_size=32, image_size=256, patch_size=16, mask_input_channels=8),
                    mask_decoder_config=dict(hidden_size=32, mlp_dim=64, num_hidden_layers=2, num_attention_heads=2,
                                             iou_head_hidden_dim=32))
    torch.manual_seed(0)
    return SamModel(cfg).eval()


def test_sam_plumbing_with_random_tiny_model(tmp_path):
    """The real automatic-mask-generation code path on a randomly initialised small SAM (no weights exist here):
    it runs, yields an id map of the image's size, is cached and recorded as source=sam."""
    from transformers import SamImageProcessor, SamProcessor

    model = _tiny_sam()
    proc = SamProcessor(image_processor=SamImageProcessor(size={"longest_edge": 256}, pad_size={"height": 256,
                                                                                                "width": 256}))
    paths = _write_images(tmp_path, n=1)
    cfg = InstanceMaskConfig(source="sam", sam_points_per_side=4, sam_points_per_batch=16, sam_pred_iou_thresh=0.0,
                             sam_stability_score_thresh=0.0, sam_device="cpu", min_mask_fraction=0.0)
    logs = []
    ms = compute_masks(cfg, tmp_path, paths, _loader(paths), log=logs.append, sam_model=model, sam_processor=proc)
    assert ms.source == "sam" and not ms.oracle
    m = ms.masks[0]
    assert m.shape == (60, 80) and m.dtype == np.int64 and m.min() >= -1
    assert (Path(ms.cache) / "0000.png").is_file()


def test_erode_boundaries_drops_thin_segments():
    from plenoci_ns.splat.masks import erode_boundaries

    ids = np.zeros((10, 10), np.int64)
    ids[:, 5:] = 1
    ids[:, 4] = 2  # a one-pixel band, as blurred edges produce
    out = erode_boundaries(ids, 1)
    assert 2 not in out and (out[:, :3] == 0).all() and (out[:, 6:] == 1).all() and (out[:, 3:6] == -1).all()


def test_erode_boundaries_keep_thin_spares_only_segments_the_band_would_mostly_remove():
    from plenoci_ns.splat.masks import erode_boundaries

    ids = np.zeros((20, 20), np.int64)
    ids[:, 10:] = 1
    ids[4:16, 4:6] = 2  # a rod two pixels wide: the 1 px band would remove all of it
    ids[0, 0] = -1  # unlabelled stays unlabelled
    out = erode_boundaries(ids, 1, keep_thin=0.5)
    assert (out[4:16, 4:6] == 2).all()  # the rod is kept whole
    assert (out[:, 9:11] == -1).all() and (out[:, 11:] == 1).all()  # the wide segments still lose their band
    assert (out[3, 3:7] == -1).all() and (out[4:16, 3] == -1).all() and out[0, 0] == -1 and (out[8, :3] == 0).all()
    plain = erode_boundaries(ids, 1)
    assert (erode_boundaries(ids, 1, keep_thin=0.0) == plain).all() and 2 not in plain


def _room_camera(W, H, f):
    """(eye [3], forward axis [3], per-pixel ray directions [H, W, 3]) of the camera `_raycast_room` looks through."""
    eye = np.array([0.0, -1.6, 1.2])
    fwd = -eye / np.linalg.norm(eye)
    right = np.cross(fwd, [0, 0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    u, v = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
    dirs = ((u - W / 2) / f)[..., None] * right - ((v - H / 2) / f)[..., None] * up + fwd
    return eye, fwd, dirs


def _raycast_room(W=96, H=72, f=90.0):
    """z-depth (metres) and object ids of a floor (1), a box (2) and a sphere (3) seen from above at an angle."""
    eye, fwd, dirs = _room_camera(W, H, f)
    t = np.full((H, W), np.inf)
    ids = np.zeros((H, W), np.int64)
    tf = -eye[2] / dirs[..., 2]  # floor z = 0
    hit = tf > 0
    t[hit], ids[hit] = tf[hit], 1
    lo, hi = np.array([-0.45, -0.2, 0.0]), np.array([-0.05, 0.2, 0.3])  # box (slab method)
    with np.errstate(divide="ignore", invalid="ignore"):
        t0, t1 = (lo - eye) / dirs, (hi - eye) / dirs
    tn, tx = np.minimum(t0, t1).max(-1), np.maximum(t0, t1).min(-1)
    hit = (tn <= tx) & (tn > 0) & (tn < t)
    t[hit], ids[hit] = tn[hit], 2
    c, r = np.array([0.4, 0.0, 0.16]), 0.16  # sphere
    oc = eye - c
    b = (dirs * oc).sum(-1)
    a = (dirs * dirs).sum(-1)
    disc = b * b - a * ((oc * oc).sum() - r * r)
    ts = (-b - np.sqrt(np.clip(disc, 0, None))) / a
    hit = (disc > 0) & (ts > 0) & (ts < t)
    t[hit], ids[hit] = ts[hit], 3
    z = t * (dirs * fwd).sum(-1)  # z-depth along the viewing axis
    z[~np.isfinite(z)] = 0
    return np.round(z * 1000) / 1000, ids, (f, f, W / 2, H / 2)  # millimetre quantisation as the PNGs


def test_geometric_segmentation_separates_objects_from_the_floor():
    from plenoci_ns.splat.masks import segment_geometric

    z, gt, K = _raycast_room()
    seg = segment_geometric(z, K, InstanceMaskConfig())
    for o in (1, 2, 3):
        sel = (gt == o) & (seg >= 0)
        vals, cnt = np.unique(seg[sel], return_counts=True)
        main = vals[cnt.argmax()]
        # the object's main segment covers most of it and holds (almost) nothing else
        assert cnt.max() > 0.8 * sel.sum(), (o, cnt.max(), sel.sum())
        assert ((seg == main) & (gt != o)).sum() < 0.02 * (seg == main).sum(), o
    # the floor's texture plays no part: a floor with no depth change is one segment whatever the image shows
    assert np.array_equal(segment_geometric(z, K, InstanceMaskConfig()), seg)


def test_training_masks_label_the_floor_at_an_objects_edge():
    """geometric_boundary_px 0 (candidate B0H, the default): the floor's pixels next to an object are labelled floor,
    so the contrastive loss pulls a floor Gaussian that renders into the object's edge back towards the floor. With
    the 1 px band (geometric_boundary_px 1, the default before 2026-12-25) those pixels are unlabelled and such
    Gaussians take the object's feature (the rods' floor ring, BENCHMARKS.md "Where the rods' floor ring comes
    from")."""
    from plenoci_ns.splat.masks import segment_geometric

    z, gt, K = _raycast_room()
    seg = segment_geometric(z, K, InstanceMaskConfig(geometric_boundary_px=0))
    floor_id = np.unique(seg[(gt == 1) & (seg >= 0)], return_counts=True)
    floor_id = floor_id[0][floor_id[1].argmax()]
    banded = segment_geometric(z, K, InstanceMaskConfig(geometric_boundary_px=1))
    banded_floor = np.bincount(banded[(gt == 1) & (banded >= 0)]).argmax()
    for o in (2, 3):
        obj = (gt == o).astype(np.uint8)
        ring = cv2.dilate(obj, np.ones((3, 3), np.uint8)).astype(bool) & (gt == 1)
        assert ring.sum() > 20, o
        main = np.bincount(seg[(gt == o) & (seg >= 0)]).argmax()
        assert (seg[ring] >= 0).mean() > 0.95 and (seg[ring] == main).mean() < 0.05, o  # labelled, not the object
        assert (seg[ring] == floor_id).mean() > 0.6, (o, (seg[ring] == floor_id).mean())
        # with the band most of the ring is unlabelled, and almost none of it is the floor's
        assert (banded[ring] >= 0).mean() < 0.5 and (banded[ring] == banded_floor).mean() < 0.2, o


def test_colour_masks_keep_their_band_and_the_depth_masks_have_none_by_default(tmp_path):
    """Masks from the colour image alone keep the 1 px band (without it a colour-only box scene's held-out instance ARI
    fell to 0.48, candidate B0); geometric_boundary_px 0 (the default since 2026-12-25) takes that band away from the
    depth masks, and None gives the depth masks of before (classical_boundary_px's band)."""
    from plenoci_ns.splat.masks import depth_band_px, segment_classical, segment_geometric, unbanded

    img = np.zeros((40, 60, 3), np.uint8)
    img[:, 30:] = 200  # two flat colour halves
    seg = segment_classical(img, None, InstanceMaskConfig())
    assert (seg[:, 29:31] == -1).all() and (seg[:, :20] >= 0).all()  # the band at the colour edge
    assert (segment_classical(img, None, unbanded(InstanceMaskConfig()))[:, 29:31] >= 0).all()
    assert depth_band_px(InstanceMaskConfig()) == 0
    assert depth_band_px(InstanceMaskConfig(geometric_boundary_px=None)) == 1
    z, gt, K = _raycast_room()
    legacy = segment_geometric(z, K, InstanceMaskConfig(geometric_boundary_px=None))
    no_band = segment_geometric(z, K, InstanceMaskConfig(geometric_boundary_px=0))
    assert np.array_equal(legacy, segment_geometric(z, K, InstanceMaskConfig(geometric_boundary_px=1)))
    assert np.array_equal(no_band, segment_geometric(z, K, InstanceMaskConfig()))  # the default: no band
    assert (legacy == -1).sum() > (no_band == -1).sum()


def _vertical_cylinder_t(eye, dirs, c, r, z0, z1, top_cap):
    """Ray parameter [H, W] where the rays ``dirs`` from ``eye`` first meet a vertical cylinder (centre ``c`` (x, y),
    radius ``r``, from z0 to z1): its side, and its top disk with ``top_cap``; inf where they miss it."""
    oc = eye[:2] - c
    a = (dirs[..., :2] ** 2).sum(-1)
    b = (dirs[..., :2] * oc).sum(-1)
    disc = b * b - a * ((oc * oc).sum() - r ** 2)
    t = (-b - np.sqrt(np.clip(disc, 0, None))) / np.maximum(a, 1e-12)  # the side
    zc = eye[2] + t * dirs[..., 2]
    side = (disc > 0) & (t > 0) & (zc >= z0) & (zc <= z1)
    if not top_cap:
        return np.where(side, t, np.inf)
    tc = (z1 - eye[2]) / dirs[..., 2]
    pc = eye[:2] + tc[..., None] * dirs[..., :2]
    cap = (tc > 0) & (((pc - c) ** 2).sum(-1) <= r ** 2)
    return np.where(cap & (~side | (tc < t)), tc, np.where(side, t, np.inf))


def _paint(z, ids, t, fwd, dirs, oid):
    """z-depth and ids with the surface at ray parameter ``t`` (inf: none) drawn as ``oid`` where it is in front."""
    zdepth = t * (dirs * fwd).sum(-1)
    hit = np.isfinite(t) & ((z == 0) | (zdepth < z))
    z, ids = z.copy(), ids.copy()
    z[hit], ids[hit] = np.round(zdepth[hit] * 1000) / 1000, oid
    return z, ids


def _raycast_pole(W=96, H=72, f=90.0, radius=0.025):
    """The room of `_raycast_room` with a thin vertical pole (id 4, ``radius`` metres, 0.6 m high, 1-3 pixels wide)
    standing on the floor behind the objects."""
    z, ids, K = _raycast_room(W, H, f)
    eye, fwd, dirs = _room_camera(W, H, f)
    t = _vertical_cylinder_t(eye, dirs, np.array([0.15, 0.45]), radius, 0.0, 0.6, top_cap=False)
    z, ids = _paint(z, ids, t, fwd, dirs, 4)
    return z, ids, K


def test_geometric_thin_px_makes_a_thin_pole_one_segment():
    """A pole 1-3 pixels wide has no usable normals (every difference across it meets a depth jump): without
    geometric_thin_px it breaks into fragments that min_mask_fraction erases; with it, one segment of its own."""
    from plenoci_ns.splat.masks import relabel, segment_geometric

    z, gt, K = _raycast_pole()
    pole = gt == 4
    width = pole.sum(1)
    assert pole.sum() >= 40 and width[width > 0].max() <= 3  # the scene is what the test is about

    def share(cfg):
        seg = relabel(segment_geometric(z, K, cfg), 0.001)
        if not (pole & (seg >= 0)).any():  # every fragment erased
            return 0.0, 0.0
        return _best_segment(seg, pole)[:2]

    jump = InstanceMaskConfig().hybrid_depth_jump  # the geometric stage of the default (hybrid) masks
    off_share, _ = share(InstanceMaskConfig(geometric_boundary_px=0, geometric_depth_jump=jump, geometric_thin_px=0))
    on_share, on_purity = share(InstanceMaskConfig(geometric_boundary_px=0, geometric_depth_jump=jump, geometric_thin_px=3))
    assert off_share < 0.5, off_share  # fragmented without it
    assert on_share > 0.8 and on_purity > 0.9, (on_share, on_purity)
    # with a 1 px band (the training masks' until 2026-12-25), geometric_keep_thin keeps the pole's segment whole
    band_share, _ = share(InstanceMaskConfig(geometric_boundary_px=1, geometric_depth_jump=jump, geometric_thin_px=3,
                                             geometric_keep_thin=0.5))
    assert band_share > 0.8, band_share
    # the other objects' segments are those without it
    for dj in (1.0, jump):
        base = segment_geometric(z, K, InstanceMaskConfig(geometric_depth_jump=dj, geometric_thin_px=0))
        seg = segment_geometric(z, K, InstanceMaskConfig(geometric_depth_jump=dj, geometric_thin_px=3))
        for o in (1, 2, 3):
            sel = gt == o
            assert np.array_equal(seg[sel] >= 0, base[sel] >= 0), (dj, o)
            pairs = np.unique(np.stack([seg[sel], base[sel]]), axis=1)  # a one-to-one relabelling
            assert np.unique(pairs[0]).size == np.unique(pairs[1]).size == pairs.shape[1], (dj, o)


def _raycast_based_pole(W=160, H=120, f=150.0, radius=0.02, base_radius=0.1, base_height=0.02):
    """`_raycast_room` with a pole (4) standing on a disk base of the same material (5): z-depth, ids, intrinsics,
    and an image: floor and walls grey with a mild texture, box red, sphere blue, pole and base one green, the
    base's top lit brighter than the pole's side."""
    z, ids, _ = _raycast_room(W, H, f)
    eye, fwd, dirs = _room_camera(W, H, f)
    for oid, r, z0, z1 in ((5, base_radius, 0.0, base_height), (4, radius, base_height, 0.5)):
        t = _vertical_cylinder_t(eye, dirs, np.array([0.15, 0.45]), r, z0, z1, top_cap=True)
        z, ids = _paint(z, ids, t, fwd, dirs, oid)
    rng = np.random.default_rng(2)
    img = np.full((H, W, 3), 0.55) + rng.normal(0, 0.02, (H, W, 3))
    img[ids == 2] = (0.75, 0.2, 0.15)
    img[ids == 3] = (0.15, 0.25, 0.7)
    img[ids == 4] = (0.12, 0.42, 0.2)
    img[ids == 5] = (0.17, 0.6, 0.28)  # the same material, brighter on a face turned to the light
    return z, ids, (f, f, W / 2, H / 2), np.clip(img, 0, 1)


def test_geometric_contact_chroma_joins_a_pole_to_its_base_and_nothing_else():
    """A pole meets its disk base at a concave crease, which the convexity test keeps apart as it keeps an object
    from the floor: two segments. geometric_contact_chroma joins them (one material, the same chromaticity under
    different shading); the floor, the box and the sphere keep their segments, and with the switch off the masks
    are those of before. (A base so low that the geometric stage leaves it in the floor, cut out later by the
    colour split, is not joined: the join runs before the colour split, where the floor is one large segment.)"""
    z, gt, K, img = _raycast_based_pole()
    obj = (gt == 4) | (gt == 5)
    assert (gt == 4).sum() >= 60 and (gt == 5).sum() >= 25  # the scene is what the test is about

    # at the crease angle the switch was chosen with (15; the default is 10 since candidate K, where the pole's
    # curved side loses a few more pixels to small pieces: share 0.84 in this scene)
    off = relabel(segment_depth_frame(img, z, K, InstanceMaskConfig(classical_boundary_px=0, geometric_crease_deg=15.0,
                                                                    geometric_contact_chroma=0.0)), 0.001)
    on_cfg = InstanceMaskConfig(classical_boundary_px=0, geometric_contact_chroma=0.05, geometric_crease_deg=15.0)
    on = relabel(segment_depth_frame(img, z, K, on_cfg), 0.001)
    share_off, _, _ = _best_segment(off, obj)
    share_on, purity_on, main = _best_segment(on, obj)
    assert share_off < 0.75, share_off  # two segments without it
    assert share_on > 0.85 and purity_on > 0.95, (share_on, purity_on)
    for o in (1, 2, 3):  # the others keep their segments, and none joins the pole's
        s_off, p_off, _ = _best_segment(off, gt == o)
        s_on, p_on, m = _best_segment(on, gt == o)
        assert m != main and abs(s_on - s_off) < 0.02 and p_on >= p_off - 0.02, (o, s_off, s_on, p_off, p_on)
    # a base of another colour (a red foot under a green pole) stays its own segment
    img2 = img.copy()
    img2[gt == 5] = (0.6, 0.15, 0.12)
    two = relabel(segment_depth_frame(img2, z, K, on_cfg), 0.001)
    assert _best_segment(two, obj)[0] < 0.75
    # off is the masks before the switch existed: the geometric stage, then the colour split; and the geometric
    # stage without the image (no chromaticity to compare) ignores the switch
    from plenoci_ns.splat.masks import segment_geometric, split_surfaces_by_colour

    off_cfg = InstanceMaskConfig(geometric_contact_chroma=0.0)
    geo = segment_geometric(z, K, replace(off_cfg, geometric_depth_jump=off_cfg.hybrid_depth_jump))
    assert np.array_equal(segment_depth_frame(img, z, K, off_cfg), split_surfaces_by_colour(geo, img, off_cfg))
    assert np.array_equal(segment_geometric(z, K, on_cfg), segment_geometric(z, K, replace(on_cfg, geometric_contact_chroma=0.0)))


def test_geometric_thin_px_off_keeps_the_mask_cache_of_earlier_versions(tmp_path):
    """The switch at 0 (with keep_thin 0: the masks before 2026-12-24) leaves the cache folder's hash as it was
    before the switch existed (same masks); the defaults get a cache of their own."""
    import cv2

    z, _, K = _raycast_room()
    img = np.zeros((*z.shape, 3), np.uint8)
    p, d = tmp_path / "images" / "f0.png", tmp_path / "depth" / "f0.png"
    p.parent.mkdir()
    d.parent.mkdir()
    cv2.imwrite(str(p), img)
    cv2.imwrite(str(d), (z * 1000).astype(np.uint16))
    kw = dict(depth_paths=[d], intrinsics=[K])
    before = InstanceMaskConfig(source="classical", geometric_thin_px=0, geometric_keep_thin=0.0,
                                geometric_crease_deg=15.0, geometric_contact_chroma=0.0,
                                geometric_boundary_px=None)  # the defaults before 2026-12-24
    off = compute_masks(before, tmp_path, [p], lambda i: img, **kw)
    on = compute_masks(InstanceMaskConfig(source="classical"), tmp_path, [p], lambda i: img, **kw)
    assert off.cache != on.cache
    assert Path(off.cache).name == "classical-55a8fd2777"  # the settings hash from before geometric_thin_px existed


def test_classical_auto_picks_hybrid_with_depth_maps(tmp_path):
    import cv2

    z, gt, K = _raycast_room()
    img = np.random.default_rng(0).integers(0, 255, (*z.shape, 3), dtype=np.uint8)  # texture everywhere
    paths, dpaths = [], []
    for k in range(2):
        p = tmp_path / "images" / f"f{k}.png"
        p.parent.mkdir(exist_ok=True)
        cv2.imwrite(str(p), img)
        d = tmp_path / "depth" / f"f{k}.png"
        d.parent.mkdir(exist_ok=True)
        cv2.imwrite(str(d), (z * 1000).astype(np.uint16))
        paths.append(p)
        dpaths.append(d)
    logs = []
    # the 1 px band (the default until 2026-12-25): without it, random texture leaves colour slivers inside the
    # box's segment (13 pieces here), which the clustering's mask affinity then joins (BENCHMARKS.md "Candidate B0")
    ms = compute_masks(InstanceMaskConfig(source="classical", geometric_boundary_px=1), tmp_path, paths, lambda i: img,
                       depth_paths=dpaths, intrinsics=[K, K], log=logs.append)
    assert ms.details["classical_mode"] == "hybrid" and "hybrid" in ms.reason
    box = (gt == 2) & (ms.masks[0] >= 0)
    # random texture does not fragment the box: no more segments than the depth alone gives it (its faces; with
    # geometric_keep_thin the narrow ones keep their band pixels)
    from plenoci_ns.splat.masks import relabel, segment_geometric
    cfg = InstanceMaskConfig(source="classical", geometric_boundary_px=1)
    geo = relabel(segment_geometric(z, K, replace(cfg, geometric_depth_jump=cfg.hybrid_depth_jump)), cfg.min_mask_fraction)
    assert np.unique(ms.masks[0][box]).size <= max(3, np.unique(geo[(gt == 2) & (geo >= 0)]).size)
    ms2 = compute_masks(InstanceMaskConfig(source="classical", geometric_boundary_px=1), tmp_path, paths, lambda i: img,
                        log=logs.append)
    assert ms2.details["classical_mode"] == "colour" and ms2.cache != ms.cache
    ms3 = compute_masks(InstanceMaskConfig(source="classical"), tmp_path, paths, lambda i: img, depth_paths=dpaths,
                        intrinsics=[K, K], log=logs.append)
    assert ms3.details["classical_mode"] == "hybrid" and ms3.cache != ms.cache  # the default: no band, its own cache


def test_hybrid_splits_a_flat_coloured_object_off_the_floor_and_keeps_the_floor_whole():
    """classical_mode='hybrid': a 'book' painted on the floor (no depth step) is in the floor's geometric segment;
    the colour split gives it its own segment, while the floor's mild texture stays one segment. With the 1 px band
    (the default until 2026-12-25); without it the book's colour edge leaves slivers beside its segment."""
    from plenoci_ns.splat.masks import segment_depth_frame, segment_geometric

    z, gt, K = _raycast_room()
    H, W = z.shape
    rng = np.random.default_rng(1)
    img = np.full((H, W, 3), 0.55) + rng.normal(0, 0.02, (H, W, 3))  # floor/walls: grey with a mild texture
    floor_px = np.argwhere(gt == 1)
    r0, c0 = floor_px[len(floor_px) * 3 // 4]  # a patch of floor away from the objects
    book = np.zeros((H, W), bool)
    book[max(0, r0 - 4):r0 + 4, max(0, c0 - 6):c0 + 6] = True
    book &= gt == 1
    img[book] = (0.8, 0.2, 0.15)
    geo = segment_geometric(z, K, InstanceMaskConfig())
    hyb = segment_depth_frame(img, z, K, InstanceMaskConfig(classical_mode="hybrid", geometric_boundary_px=1))
    inner = book & (geo >= 0) & (hyb >= 0)
    floor_seg = np.bincount(geo[(gt == 1) & (geo >= 0)]).argmax()
    assert (geo[inner] == floor_seg).all()  # geometric: the book is floor
    vals, cnt = np.unique(hyb[inner], return_counts=True)
    bseg = vals[cnt.argmax()]
    assert cnt.max() > 0.8 * inner.sum() and ((hyb == bseg) & ~book).sum() <= 0.1 * (hyb == bseg).sum()
    rest = (gt == 1) & ~book & (hyb >= 0)
    assert np.bincount(hyb[rest]).max() > 0.95 * rest.sum()  # the textured floor is not fragmented


def test_mask_cache_writes_from_concurrent_writers_do_not_collide(tmp_path):
    """Two trainings of one capture at once fill the same cache (the benchmark's --jobs): each writer's temporary
    file is its own, so no writer renames another's away, and the file left is one writer's complete mask."""
    from concurrent.futures import ThreadPoolExecutor

    from plenoci_ns.splat.masks import _read_png_ids, _write_png_ids

    path = tmp_path / "frame_0000.png"
    arrays = [np.full((120, 160), k, dtype=np.int64) for k in range(8)]

    def write(k):
        for _ in range(25):
            _write_png_ids(path, arrays[k])

    with ThreadPoolExecutor(8) as ex:
        for f in [ex.submit(write, k) for k in range(8)]:
            f.result()  # raised FileNotFoundError when the writers shared one temporary name
    got = _read_png_ids(path) - 1
    assert any(np.array_equal(got, a) for a in arrays)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["frame_0000.png"]  # no temporary file left behind


def test_crease_angle_keeps_a_box_out_of_the_floor_on_a_benchmark_frame():
    """Candidate K (geometric_crease_deg 10): one calib frame of the benchmark suite (tests/data/crease_leak, a box
    seen at a grazing angle) where the box-smoothed normals turn gradually across its bottom edge. At 15 degrees the
    box's best segment is mostly floor; at the default 10 it is the box's own."""
    img, z, gt, K, meta = _benchmark_frame("crease_leak")
    box = gt == meta["object_id"]
    assert InstanceMaskConfig().geometric_crease_deg == 10.0

    def best(cfg):
        return _best_segment(relabel(segment_depth_frame(img, z, K, cfg), cfg.min_mask_fraction), box)[:2]

    share15, purity15 = best(InstanceMaskConfig(geometric_crease_deg=15.0))
    share10, purity10 = best(InstanceMaskConfig())
    assert purity15 < 0.5, purity15
    assert share10 >= 0.8 and purity10 >= 0.9, (share10, purity10)


def test_contact_join_makes_each_rod_one_segment_on_a_benchmark_frame():
    """Candidate KC (geometric_contact_chroma 0.05 on top of creases of 10 degrees): one calib frame of the benchmark
    suite (tests/data/rod_contact) with three rods, each a pole on a disk base of one material. Without the join each
    rod's best segment holds about half of it (pole or base); with the default each holds >= 80 % of it, pure, and
    every other object and the floor keep exactly the best segment they had."""
    img, z, gt, K, meta = _benchmark_frame("rod_contact")
    assert InstanceMaskConfig().geometric_contact_chroma == 0.05

    def masks(cfg):
        return relabel(segment_depth_frame(img, z, K, cfg), cfg.min_mask_fraction)

    off, on = masks(InstanceMaskConfig(geometric_contact_chroma=0.0)), masks(InstanceMaskConfig())
    rods = meta["rod_ids"]
    rod_segments = set()
    for r in rods:
        sel = gt == r
        assert sel.sum() >= 100, (r, sel.sum())  # the frame is what the test is about
        assert _best_segment(off, sel)[0] < 0.6, r
        share, purity, main = _best_segment(on, sel)
        assert share >= 0.8 and purity >= 0.95, (r, share, purity)
        rod_segments.add(main)
    for o in np.unique(gt):
        sel = gt == o
        if o in rods or sel.sum() < 30:
            continue
        s_off, p_off, _ = _best_segment(off, sel)
        s_on, p_on, m = _best_segment(on, sel)
        assert m not in rod_segments and abs(s_on - s_off) < 1e-9 and abs(p_on - p_off) < 1e-9, (o, s_off, s_on, p_off, p_on)
