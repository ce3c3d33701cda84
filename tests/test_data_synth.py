"""Synthetic benchmark (Mitsuba 3, llvm_ad_rgb): layout, camera/depth conventions, ground-truth semantics, CLI."""

import json
import math
import time

import numpy as np
import pytest

from plenoci_ns.data import synth_scenes as S
from plenoci_ns.data.scene_pair import GEOMETRIC, APPEARANCE, IGNORE, ScenePair, load_transforms, read_change_mask, split_of

synth = pytest.importorskip("plenoci_ns.data.synth")
try:
    synth.require_mitsuba()
except synth.MitsubaUnavailable as e:  # optional extra: pip install -e .[synth] and apt-get install libllvm19
    pytest.skip(f"Mitsuba unavailable: {e}", allow_module_level=True)

import cv2  # noqa: E402

SMALL = dict(width=96, height=72, spp=16, max_depth=4, n_before=8, n_after=15)


@pytest.fixture(scope="module")
def mixed_pair(tmp_path_factory):
    out = tmp_path_factory.mktemp("synth") / "mixed_move_recolor"
    out.mkdir()
    t = time.time()
    info = synth.generate_pair(S.make_pair("mixed_move_recolor", 0), synth.RenderSettings(**SMALL), out)
    info["_seconds"] = time.time() - t
    return out, info


def _backproject(meta, frame, depth_mm):
    h, w = depth_mm.shape
    u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    z = depth_mm.astype(np.float64) / 1000.0
    cam = np.stack([(u - meta["cx"]) / meta["fl_x"] * z, -(v - meta["cy"]) / meta["fl_y"] * z, -z], -1)  # OpenGL camera
    c2w = np.asarray(frame["transform_matrix"])
    return cam @ c2w[:3, :3].T + c2w[:3, 3]


def test_layout_and_split(mixed_pair):
    root, info = mixed_pair
    pair = ScenePair(root)
    pair.validate()
    after = load_transforms(root / "after" / "transforms.json")
    train, test = split_of(after, root / "after")
    assert [p.split("/")[-1] for p in test] == ["frame_0004.png", "frame_0009.png", "frame_0014.png"]
    assert pair.eval_stems() == ["frame_0004", "frame_0009", "frame_0014"]
    assert len(load_transforms(root / "before" / "transforms.json")["frames"]) == SMALL["n_before"]
    for stem in pair.eval_stems():
        m = read_change_mask(pair.change_mask_path(stem))
        assert m.shape == (SMALL["height"], SMALL["width"])
    img = cv2.imread(str(root / "after" / "images" / "frame_0000.png"))
    assert img.shape == (72, 96, 3) and img.std() > 10
    assert cv2.imread(str(root / "preview.png")).shape[1] == 3 * cv2.imread(str(root / "preview.png")).shape[0] * 96 // 72
    pj = json.loads((root / "pair.json").read_text())
    assert {c["kind"] for c in pj["changes"]} == {"geometric", "appearance"}
    # before and after trajectories differ
    cb = np.array([f["transform_matrix"] for f in load_transforms(root / "before")["frames"]])[:, :3, 3]
    ca = np.array([f["transform_matrix"] for f in after["frames"]])[:, :3, 3]
    assert np.min(np.linalg.norm(cb[:, None] - ca[None], axis=-1)) > 0.05


def test_depth_pose_and_intrinsics_agree_with_geometry(mixed_pair):
    """Back-projecting depth with the written intrinsics and pose lands ground pixels on z = 0 and sphere pixels on
    the sphere: checks the depth definition (z-depth, mm) and the OpenGL camera-to-world convention."""
    root, info = mixed_pair
    meta = load_transforms(root / "after")
    objs = {o["name"]: o for o in info["objects"]["after"]}
    globe = objs["globe"]
    centre = np.array([*globe["position"], globe["size"][0]])
    checked = 0
    for fr in meta["frames"][:6]:
        d = cv2.imread(str(root / "after" / fr["depth_file_path"]), cv2.IMREAD_UNCHANGED)
        inst = cv2.imread(str(root / "after" / fr["instance_path"]), cv2.IMREAD_UNCHANGED)
        assert d.dtype == np.uint16 and inst.dtype == np.uint8
        p = _backproject(meta, fr, d)
        ground = (inst == S.GROUND_ID) & (d > 0) & (d < 4000)
        assert ground.sum() > 100
        assert np.abs(p[ground][:, 2]).max() < 0.004  # mm quantisation at <= 4 m
        sph = inst == globe["instance_id"]
        if sph.sum() > 20:
            r = np.linalg.norm(p[sph] - centre, axis=1)
            assert np.abs(r - globe["size"][0]).max() < 0.004
            checked += 1
        assert (d[inst == 0] == 0).all()
    assert checked >= 1


def test_mitsuba_sensor_matches_pixel_centre_rays():
    """Mitsuba's rendered world positions (position AOV through the sensor) equal our pixel-centre ray casts on the
    ground plane, so images, depth and instance maps share one camera model."""
    import mitsuba as mi

    st = synth.RenderSettings(width=64, height=48, spp=16, max_depth=2)
    r = synth.SceneRenderer(S.make_pair("nochange", 0).before, st)
    c2w = S.AFTER_ORBIT.poses(5, seed=3)[2]
    r.params["sensor.to_world"] = mi.ScalarTransform4f((c2w @ synth._GL_TO_MI).tolist())
    r.params.update()
    aov = mi.load_dict({"type": "aov", "aovs": "pp:position"})
    pos = np.array(mi.render(r.scene, r.params, integrator=aov, spp=16, seed=1))[..., :3]
    _, inst = r.raycast(c2w)
    o, d = r.rays(c2w)
    t = -o[:, 2] / d[:, 2]  # intersect the ground plane z = 0
    ours = (o + t[:, None] * d).reshape(48, 64, 3)
    interior = cv2.erode((inst == S.GROUND_ID).astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    interior &= np.linalg.norm(ours - c2w[:3, 3], axis=-1) < 3.0
    assert interior.sum() > 300
    err = np.linalg.norm(pos[interior] - ours[interior], axis=-1)
    dist = np.linalg.norm(ours[interior] - c2w[:3, 3], axis=-1)
    assert np.median(err / dist) < 2e-3  # a pixel at 64 px is ~1.3e-2 rad


def test_ground_truth_semantics(mixed_pair):
    root, info = mixed_pair
    pair = ScenePair(root)
    ids = {c["object"]: c["instance_id"] for c in info["changes"]}
    saw_geo = saw_app = saw_former_place = saw_indirect = False
    for stem in pair.eval_stems():
        m = read_change_mask(pair.change_mask_path(stem))
        inst = cv2.imread(str(root / "after" / "instance" / f"{stem}.png"), cv2.IMREAD_UNCHANGED)
        # appearance-changed pixels are exactly the book's pixels (away from the ignore band)
        assert (inst[m == APPEARANCE] == ids["book"]).all()
        # geometric pixels: the moved block as seen now, or its former place (shows something else now)
        former = (m == GEOMETRIC) & (inst != ids["block"])
        saw_former_place |= bool(former.sum() > 5)
        saw_geo |= bool((m == GEOMETRIC).any())
        saw_app |= bool((m == APPEARANCE).any())
        # the ignore band separates classes: no changed pixel touches an unchanged one
        for c in (GEOMETRIC, APPEARANCE):
            grown = cv2.dilate((m == c).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
            assert not (grown & (m == 0)).any()
        assert (m == IGNORE).any()
        near = cv2.dilate(np.isin(m, (GEOMETRIC, APPEARANCE)).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
        saw_indirect |= bool(((m == IGNORE) & ~near).sum() > 5)  # shadows / reflections of changed objects
    assert saw_geo and saw_app and saw_former_place and saw_indirect


def test_unchanged_pairs_have_no_labelled_change():
    relit = S.make_pair("lighting_relit", 0)
    assert relit.changes == [] and relit.before.objects == relit.after.objects
    assert relit.before.lighting != relit.after.lighting
    none = S.make_pair("nochange", 0)
    assert none.changes == [] and none.before == none.after
    for name in S.PAIR_NAMES:
        spec = S.make_pair(name, 0)
        for st in (spec.before, spec.after):  # objects do not overlap
            for i, a in enumerate(st.objects):
                for b in st.objects[i + 1 :]:
                    assert math.dist(a.position, b.position) >= a.footprint_radius + b.footprint_radius


def test_render_is_deterministic_up_to_mitsuba_noise():
    st = synth.RenderSettings(width=48, height=36, spp=16, max_depth=3)
    r = synth.SceneRenderer(S.make_pair("geometric_move", 0).before, st)
    c2w = S.BEFORE_ORBIT.poses(4, seed=1)[1]
    a, b = synth._srgb8(r.render(c2w, 7)).astype(int), synth._srgb8(r.render(c2w, 7)).astype(int)
    c = synth._srgb8(r.render(c2w, 8)).astype(int)
    assert np.abs(a - b).max() <= 2 and np.abs(a - b).mean() < 0.05
    assert np.abs(a - c).mean() > 0.5  # a different seed gives different noise


def test_cli_end_to_end_and_refuses_to_overwrite(tmp_path, capsys):
    import tyro

    from plenoci_ns.scripts.synth import SynthConfig, main

    args = ["--output-dir", str(tmp_path), "--pairs", "nochange", "--small", "--width", "32", "--height", "24",
            "--spp", "4", "--n-before", "3", "--n-after", "5", "--points", "500"]
    cfg = tyro.cli(SynthConfig, args=args)
    assert cfg.settings().max_depth == 6 and cfg.settings().spp == 4
    main(cfg)
    pair = ScenePair(tmp_path / "nochange")
    pair.validate()
    assert not read_change_mask(pair.change_mask_path("frame_0004")).any()  # no change: all-zero ground truth
    from plenoci_ns.data.colmap_utils import read_ply_xyz

    for cap in ("before", "after"):  # points back-projected from depth lie on the scene (the ground is z = 0)
        xyz = read_ply_xyz(tmp_path / "nochange" / cap / load_transforms(tmp_path / "nochange" / cap)["ply_file_path"])
        assert len(xyz) == 500 and np.abs(xyz[:, :2]).max() <= S.GROUND_HALF_SIZE + 1e-3
        assert (xyz[:, 2] > -1e-3).all() and (np.abs(xyz[:, 2]) < 2e-3).mean() > 0.5
    before = (tmp_path / "nochange" / "pair.json").read_text()
    with pytest.raises(SystemExit, match="--overwrite"):
        main(tyro.cli(SynthConfig, args=args))
    assert (tmp_path / "nochange" / "pair.json").read_text() == before
    with pytest.raises(SystemExit, match="square"):
        main(tyro.cli(SynthConfig, args=args + ["--spp", "5", "--overwrite"]))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["nochange"]  # no temp folders left behind


def test_change_mask_rules_on_hand_made_maps():
    """Exact semantics of the class mask on hand-made instance maps and renders."""
    h, w = 20, 30
    after, before = np.ones((h, w), np.int16), np.ones((h, w), np.int16)  # ground everywhere
    after[2:8, 2:8] = 5  # object 5 moved from (12:18, 2:8) to (2:8, 2:8)
    before[12:18, 2:8] = 5
    after[2:8, 20:26] = before[2:8, 20:26] = 6  # object 6 recoloured in place
    after[12:16, 20:26] = before[12:16, 20:26] = 7  # object 7 unchanged
    changes = [S.Change("a", 5, "geometric", "move"), S.Change("b", 6, "appearance", "recolor")]
    rgb_a, rgb_b = np.full((h, w, 3), 0.3, np.float32), np.full((h, w, 3), 0.3, np.float32)
    rgb_a[17:20, 14:18] = 0.05  # a shadow of the moved object on the unchanged ground, far from the change
    m = synth.change_mask(after, before, changes, rgb_a, rgb_b, band=1, threshold=0.05)
    assert (m[3:7, 3:7] == GEOMETRIC).all() and (m[13:17, 3:7] == GEOMETRIC).all()  # new place and former place
    assert (m[3:7, 21:25] == APPEARANCE).all()
    assert (m[12:16, 21:25] == 0).all() and m[10, 14] == 0
    assert (m[1, 2:8] == IGNORE).all() and (m[2, 2:8] == IGNORE).all() and m[0, 4] == 0  # 1 px each side
    assert (m[18:20, 15:17] == IGNORE).all()  # the shadow
    assert set(np.unique(m)) == {0, GEOMETRIC, APPEARANCE, IGNORE}
    m0 = synth.change_mask(after, after, [], rgb_a, rgb_a, band=1, threshold=0.05)
    assert not m0.any()
