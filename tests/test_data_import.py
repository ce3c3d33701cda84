"""Importers for PASLCD and CL-Splats on tiny fixtures built here in the published layouts (COLMAP 3.x models:
cameras/images/points3D only)."""

import json
from pathlib import Path

import numpy as np
import pytest

pycolmap = pytest.importorskip("pycolmap")
import cv2  # noqa: E402

from plenoci_ns.data.colmap_utils import read_ply_xyz  # noqa: E402
from plenoci_ns.data.importers import import_clsplats, import_paslcd  # noqa: E402
from plenoci_ns.data.scene_pair import ScenePair, ScenePairError, load_transforms, read_change_mask  # noqa: E402

W, H = 64, 48
PARAMS = [52.0, 50.0, 31.0, 25.0, -0.12, 0.02, 0.001, -0.002]  # OPENCV fx fy cx cy k1 k2 p1 p2


def _texture(seed):
    rng = np.random.default_rng(seed)
    small = rng.integers(0, 255, (6, 8, 3)).astype(np.uint8)
    return cv2.resize(small, (W, H), interpolation=cv2.INTER_CUBIC)  # smooth, so bilinear resampling is accurate


def _cam_from_world(i, n):
    """A ring of cameras looking at the origin (COLMAP: x right, y down, z forward)."""
    a = 2 * np.pi * i / n
    eye = np.array([2.0 * np.cos(a), 2.0 * np.sin(a), 0.8])
    z = -eye / np.linalg.norm(eye)
    x = np.cross(z, [0, 0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    return R, -R @ eye


def _distort(cam, img):
    """The image a distorted camera sees of the pinhole image ``img`` (same fx, fy, cx, cy)."""
    u, v = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
    xy = np.asarray(cam.cam_from_img(np.stack([u.ravel(), v.ravel()], -1)))
    p = list(cam.params)
    mx = (xy[:, 0] * p[0] + p[2] - 0.5).reshape(H, W).astype(np.float32)
    my = (xy[:, 1] * p[1] + p[3] - 0.5).reshape(H, W).astype(np.float32)
    return cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)


def build_colmap_scene(images_dir: Path, sparse_dir: Path, names: list[str], text: bool = False, params=PARAMS):
    """Write images (distorted renderings of known pinhole images) and a COLMAP model over them."""
    rec = pycolmap.Reconstruction()
    cam = pycolmap.Camera.create_from_model_name(1, "OPENCV", params[0], W, H)
    cam.params = params
    rec.add_camera_with_trivial_rig(cam)
    pts = np.random.default_rng(0).uniform(-0.3, 0.3, (12, 3))
    truth = {}
    images_dir.mkdir(parents=True)
    for i, name in enumerate(names):
        R, t = _cam_from_world(i, len(names))
        cfw = pycolmap.Rigid3d(pycolmap.Rotation3d(R), t)
        uv = np.asarray(cam.img_from_cam(pts @ R.T + t))
        rec.add_image_with_trivial_frame(pycolmap.Image(name=name, keypoints=uv, camera_id=1, image_id=i + 1), cfw)
        pin = _texture(i)
        truth[Path(name).stem] = (pin, R, t)
        path = images_dir / name
        ok = cv2.imwrite(str(path), _distort(cam, pin), [cv2.IMWRITE_JPEG_QUALITY, 100])
        assert ok
    for j in range(len(pts)):
        tr = pycolmap.Track()
        for i in range(len(names)):
            if (i + j) % 3:  # each point seen by two thirds of the images
                tr.add_element(i + 1, j)
        rec.add_point3D(pts[j], tr, np.array([200, 100, 50], np.uint8))
    sparse_dir.mkdir(parents=True)
    rec.write_text(sparse_dir) if text else rec.write(sparse_dir)
    for legacy_absent in ("rigs", "frames"):  # COLMAP 3.x models, as published, have no rigs/frames files
        for ext in (".bin", ".txt"):
            (sparse_dir / f"{legacy_absent}{ext}").unlink(missing_ok=True)
    return truth, pts


def _project_gl(meta, frame, X):
    c2w = np.asarray(frame["transform_matrix"])
    xc = (X - c2w[:3, 3]) @ c2w[:3, :3]  # world -> OpenGL camera
    return np.stack([meta["cx"] + meta["fl_x"] * xc[:, 0] / -xc[:, 2], meta["cy"] - meta["fl_y"] * xc[:, 1] / -xc[:, 2]], -1)


@pytest.fixture()
def paslcd(tmp_path):
    inst = tmp_path / "PASLCD" / "Cantina" / "Instance_1"
    names = [f"IMG_{i:04d}.png" for i in range(6)] + [f"IMG_test_{i:04d}.png" for i in range(10)]
    truth, pts = build_colmap_scene(inst / "images", inst / "sparse" / "0", names)
    (inst / "gt_mask").mkdir()
    for n in names:
        if "test" in n:
            m = np.zeros((H, W), np.uint8)
            m[10:30, 20:44] = 255
            cv2.imwrite(str(inst / "gt_mask" / (Path(n).stem + ".png")), m)
    (tmp_path / "PASLCD" / "Cantina" / "Instance_2").mkdir()
    return inst, truth, pts


def test_paslcd_import(paslcd, tmp_path):
    inst, truth, pts = paslcd
    out = import_paslcd(inst, tmp_path / "pair")
    pair = ScenePair(out)
    pair.validate()
    b, a = load_transforms(out / "before"), load_transforms(out / "after")
    assert len(b["frames"]) == 6 and len(a["frames"]) == 10
    assert all("test" in f["file_path"] for f in a["frames"]) and not any("test" in f["file_path"] for f in b["frames"])
    assert pair.eval_stems() == ["IMG_test_0004", "IMG_test_0009"]
    # undistortion: the written image is the pinhole image the distorted one was made from
    for meta, cap in ((b, "before"), (a, "after")):
        for fr in meta["frames"][:3]:
            stem = Path(fr["file_path"]).stem
            got = cv2.imread(str(out / cap / fr["file_path"])).astype(float)
            pin = truth[stem][0].astype(float)
            dist = cv2.imread(str(inst / "images" / f"{stem}.png")).astype(float)
            inner = (slice(6, H - 6), slice(6, W - 6))
            assert np.abs(got - pin)[inner].mean() < 2.0
            assert np.abs(dist - pin)[inner].mean() > 3 * np.abs(got - pin)[inner].mean()
            # poses: projecting with the written pinhole + OpenGL c2w equals projecting with COLMAP (undistorted)
            _, R, t = truth[stem]
            xc = pts @ R.T + t
            uv_colmap = np.stack([PARAMS[0] * xc[:, 0] / xc[:, 2] + PARAMS[2], PARAMS[1] * xc[:, 1] / xc[:, 2] + PARAMS[3]], -1)
            assert np.allclose(_project_gl(meta, fr, pts), uv_colmap, atol=1e-6)
    # ground truth: binary 255 -> 1 (changed), borders that leave the source image -> 255 (ignore)
    for stem in pair.eval_stems():
        m = read_change_mask(pair.change_mask_path(stem))
        assert set(np.unique(m)) <= {0, 1, 255} and (m == 1).sum() > 300
        assert m[20, 32] == 1 and m[40, 10] == 0
    pj = json.loads((out / "pair.json").read_text())
    assert pj["name"] == "Cantina_Instance_1" and "binary" in pj["change_classes"]
    # sparse points per capture: points seen by at least one image of that capture
    assert 0 < len(read_ply_xyz(out / "before" / "sparse_pc.ply")) <= len(pts)
    assert b["ply_file_path"] == "sparse_pc.ply"
    assert "mask_path" not in b["frames"][0]  # barrel distortion: the pinhole image is fully covered


def test_pincushion_undistortion_writes_training_masks(tmp_path):
    """Where the undistorted pinhole image sees outside the source image, nerfstudio masks (mask_path) say so and
    ground-truth masks are 255 (ignore) there."""
    inst = tmp_path / "Pots" / "Instance_1"
    names = [f"p_{i}.png" for i in range(3)] + [f"p_test_{i}.png" for i in range(5)]
    build_colmap_scene(inst / "images", inst / "sparse" / "0", names, params=[52.0, 50.0, 31.0, 25.0, 0.25, 0.05, 0.0, 0.0])
    (inst / "gt_mask").mkdir()
    for n in names[3:]:
        cv2.imwrite(str(inst / "gt_mask" / (Path(n).stem + ".png")), np.zeros((H, W), np.uint8))
    out = import_paslcd(inst, tmp_path / "pair")
    a = load_transforms(out / "after")
    for fr in a["frames"]:
        valid = cv2.imread(str(out / "after" / fr["mask_path"]), cv2.IMREAD_UNCHANGED)
        assert valid[H // 2, W // 2] == 255 and valid[0, 0] == 0 and 0.02 < (valid == 0).mean() < 0.5
        img = cv2.imread(str(out / "after" / fr["file_path"]))
        far = cv2.erode((valid == 0).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0  # bilinear blends 1 px
        assert far.any() and (img[far] == 0).all() and img[valid == 255].mean() > 30
        if "change_mask_path" in fr:
            gt = read_change_mask(out / "after" / fr["change_mask_path"])
            assert (gt[valid == 0] == 255).all() and (gt[valid == 255] == 0).all()


def test_paslcd_errors(paslcd, tmp_path):
    inst, _, _ = paslcd
    with pytest.raises(ScenePairError, match="--instance"):
        import_paslcd(inst.parent, tmp_path / "p1")
    assert import_paslcd(inst.parent, tmp_path / "p2", instance=1).name == "p2"
    with pytest.raises(FileExistsError, match="--overwrite"):
        import_paslcd(inst, tmp_path / "p2")
    (inst / "gt_mask" / "IMG_test_0009.png").unlink()
    with pytest.raises(ScenePairError, match="IMG_test_0009"):
        import_paslcd(inst, tmp_path / "p3")
    assert not (tmp_path / "p3").exists()
    (inst / "images" / "IMG_0002.png").unlink()
    with pytest.raises(ScenePairError, match="IMG_0002.png"):
        import_paslcd(inst, tmp_path / "p4", overwrite=True)
    for f in (inst / "sparse" / "0").glob("images.*"):
        f.unlink()
    with pytest.raises(ScenePairError, match="images.bin"):
        import_paslcd(inst, tmp_path / "p5")


def test_clsplats_import(tmp_path):
    scene = tmp_path / "cl_splats" / "kitchen"
    names = [f"day_0_frame_{i:05d}.jpg" for i in range(7)] + [f"day_1_frame_{i:05d}.jpg" for i in range(6)] + [f"day_2_frame_{i:05d}.jpg" for i in range(5)]
    truth, pts = build_colmap_scene(scene / "images", scene / "sparse" / "0", names, text=True)
    out = import_clsplats(scene, tmp_path / "pair")
    b, a = load_transforms(out / "before"), load_transforms(out / "after")
    assert [Path(f["file_path"]).stem for f in b["frames"]] == [f"day_0_frame_{i:05d}" for i in range(7)]
    assert [Path(f["file_path"]).stem for f in a["frames"]] == [f"day_1_frame_{i:05d}" for i in range(6)]
    assert a["test_filenames"] == ["images/day_1_frame_00004.png"] and "test_filenames" not in b
    assert not (out / "after" / "change").exists()
    pj = json.loads((out / "pair.json").read_text())
    assert pj["timesteps"] == {"before": 0, "after": 1, "present": [0, 1, 2]}
    fr = a["frames"][0]
    _, R, t = truth[Path(fr["file_path"]).stem]
    xc = pts @ R.T + t
    assert np.allclose(_project_gl(a, fr, pts), np.stack([PARAMS[0] * xc[:, 0] / xc[:, 2] + PARAMS[2], PARAMS[1] * xc[:, 1] / xc[:, 2] + PARAMS[3]], -1), atol=1e-6)
    # explicit days and masks
    masks = tmp_path / "masks"
    masks.mkdir()
    for i in range(5):
        cv2.imwrite(str(masks / f"day_2_frame_{i:05d}.png"), np.full((H, W), 255, np.uint8))
    out2 = import_clsplats(scene, tmp_path / "pair2", before_day=0, after_day=2, masks_dir=masks)
    m = read_change_mask(ScenePair(out2).change_mask_path("day_2_frame_00004"))
    assert (m[8:-8, 8:-8] == 1).all()
    with pytest.raises(ScenePairError, match=r"present: \[0, 1, 2\]"):
        import_clsplats(scene, tmp_path / "pair3", before_day=2)
    with pytest.raises(ScenePairError, match="no mask is named"):
        import_clsplats(scene, tmp_path / "pair4", masks_dir=masks)


def test_clsplats_rejects_names_without_timestep(tmp_path):
    scene = tmp_path / "s"
    build_colmap_scene(scene / "images", scene / "sparse" / "0", ["day_0_a.jpg", "day_0_b.jpg", "frame_c.jpg", "day_1_d.jpg", "day_1_e.jpg"])
    with pytest.raises(ScenePairError, match="frame_c.jpg"):
        import_clsplats(scene, tmp_path / "out")


def test_import_cli(paslcd, tmp_path, capsys):
    import tyro

    from plenoci_ns.scripts.import_pair import Command, main

    inst, _, _ = paslcd
    main(tyro.cli(Command, args=["paslcd", "--scene", str(inst.parent), "--instance", "1", "--output-dir", str(tmp_path / "o")]))
    assert ScenePair(tmp_path / "o").has_change_gt()
    with pytest.raises(SystemExit):
        main(tyro.cli(Command, args=["paslcd", "--scene", str(inst), "--output-dir", str(tmp_path / "o")]))
    assert "--overwrite" in capsys.readouterr().err
