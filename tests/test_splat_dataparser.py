"""Scene-pair dataparser: splits, one world frame for both captures, its record, seed points."""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from plenoci_ns.data.scene_pair import ScenePairError
from plenoci_ns.splat.dataparser import ScenePairDataParserConfig, read_ply_points


def _capture(d: Path, n: int, offset=(0.0, 0.0, 0.0), split=True, radius=4.0):
    (d / "images").mkdir(parents=True)
    frames = []
    for i in range(n):
        a = 2 * math.pi * i / n
        eye = np.array([radius * math.cos(a), radius * math.sin(a), 1.5]) + np.array(offset)
        fwd = -eye / np.linalg.norm(eye)
        right = np.cross(fwd, [0, 0, 1.0]); right /= np.linalg.norm(right)
        up = np.cross(right, fwd)
        c2w = np.eye(4)
        c2w[:3, 0], c2w[:3, 1], c2w[:3, 2], c2w[:3, 3] = right, up, -fwd, eye
        name = f"images/{i:04d}.png"
        cv2.imwrite(str(d / name), np.full((12, 16, 3), 10 * i, np.uint8))
        frames.append({"file_path": name, "transform_matrix": c2w.tolist()})
    meta = {"camera_model": "OPENCV", "fl_x": 20.0, "fl_y": 20.0, "cx": 8.0, "cy": 6.0, "w": 16, "h": 12,
            "frames": frames}
    if split:
        meta["test_filenames"] = [frames[1]["file_path"], frames[3]["file_path"]]
    (d / "transforms.json").write_text(json.dumps(meta))
    return meta


def _parse(data: Path, split="train", **kw):
    cfg = ScenePairDataParserConfig(data=data, downscale_factor=1, **kw)
    return cfg.setup().get_dataparser_outputs(split=split)


def test_split_honours_test_filenames_and_default(tmp_path):
    _capture(tmp_path / "p" / "before", 8)
    tr = _parse(tmp_path / "p" / "before", "train")
    te = _parse(tmp_path / "p" / "before", "test")
    va = _parse(tmp_path / "p" / "before", "val")
    assert [p.name for p in te.image_filenames] == ["0001.png", "0003.png"] == [p.name for p in va.image_filenames]
    assert len(tr.image_filenames) == 6
    _capture(tmp_path / "q" / "before", 10, split=False)  # default: every 5th from the 5th held out
    te = _parse(tmp_path / "q" / "before", "test")
    assert [p.name for p in te.image_filenames] == ["0004.png", "0009.png"]


def test_pair_frame_applies_before_normalisation_to_after(tmp_path):
    _capture(tmp_path / "p" / "before", 8)
    _capture(tmp_path / "p" / "after", 6, offset=(0.7, -0.2, 0.1), radius=3.0)
    b = _parse(tmp_path / "p" / "before")
    a = _parse(tmp_path / "p" / "after")
    rb, ra = b.metadata["plenoci"]["world_frame"], a.metadata["plenoci"]["world_frame"]
    assert rb["one_frame"] and ra["one_frame"]
    assert rb["transform"] == ra["transform"] and rb["scale"] == ra["scale"]
    assert ra["reference"] == rb["reference"] and ra["reference"].endswith("before/transforms.json")
    # the after cameras are moved by exactly the before capture's transform
    T = torch.cat([torch.tensor(ra["transform"]), torch.tensor([[0, 0, 0, 1.0]])])
    raw = json.loads((tmp_path / "p" / "after" / "transforms.json").read_text())
    sel = [f for f in raw["frames"] if f["file_path"] not in raw["test_filenames"]]
    expect = T @ torch.tensor(sel[0]["transform_matrix"], dtype=torch.float32)
    expect[:3, 3] *= ra["scale"]
    assert torch.allclose(a.cameras.camera_to_worlds[0], expect[:3], atol=1e-5)
    assert torch.allclose(a.dataparser_transform, torch.tensor(ra["transform"]))


def test_own_frame_is_flagged_and_data_frame_is_identity(tmp_path):
    _capture(tmp_path / "p" / "before", 8)
    _capture(tmp_path / "p" / "after", 6, offset=(0.7, -0.2, 0.1), radius=3.0)
    own_b = _parse(tmp_path / "p" / "before", world_frame="own").metadata["plenoci"]["world_frame"]
    own_a = _parse(tmp_path / "p" / "after", world_frame="own").metadata["plenoci"]["world_frame"]
    assert own_a["one_frame"] is False and own_a["transform"] != own_b["transform"]
    d = _parse(tmp_path / "p" / "after", world_frame="data")
    rec = d.metadata["plenoci"]["world_frame"]
    assert rec["one_frame"] and rec["scale"] == 1.0 and rec["transform"] == torch.eye(4)[:3].tolist()
    raw = json.loads((tmp_path / "p" / "after" / "transforms.json").read_text())
    assert torch.allclose(d.cameras.camera_to_worlds[0], torch.tensor(raw["frames"][0]["transform_matrix"])[:3],
                          atol=1e-6)


def test_errors_name_the_file(tmp_path):
    meta = _capture(tmp_path / "c", 4)
    (tmp_path / "c" / "images" / "0002.png").unlink()
    with pytest.raises(ScenePairError, match="0002.png"):
        _parse(tmp_path / "c")
    meta["test_filenames"] = ["images/nope.png"]
    (tmp_path / "c" / "transforms.json").write_text(json.dumps(meta))
    with pytest.raises(ScenePairError, match="transforms.json"):
        _parse(tmp_path / "c")


def test_seed_points_ascii_and_binary_ply(tmp_path):
    meta = _capture(tmp_path / "p" / "before", 6)
    xyz = np.array([[0.1, 0.2, 0.3], [1.0, -1.0, 0.5]], np.float32)
    rgb = np.array([[255, 0, 0], [0, 128, 255]], np.uint8)
    ply = tmp_path / "p" / "before" / "pts.ply"
    hdr = ("ply\nformat binary_little_endian 1.0\nelement vertex 2\nproperty float x\nproperty float y\n"
           "property float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n")
    rec = np.zeros(2, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("r", "u1"), ("g", "u1"), ("b", "u1")])
    rec["x"], rec["y"], rec["z"] = xyz.T
    rec["r"], rec["g"], rec["b"] = rgb.T
    ply.write_bytes(hdr.encode() + rec.tobytes())
    p, c = read_ply_points(ply)
    assert np.allclose(p, xyz) and np.array_equal(c, rgb)
    meta["ply_file_path"] = "pts.ply"
    (tmp_path / "p" / "before" / "transforms.json").write_text(json.dumps(meta))
    out = _parse(tmp_path / "p" / "before")
    rec = out.metadata["plenoci"]["world_frame"]
    T = torch.cat([torch.tensor(rec["transform"]), torch.tensor([[0, 0, 0, 1.0]])])
    expect = (torch.cat([torch.from_numpy(xyz), torch.ones(2, 1)], 1) @ T.T)[:, :3] * rec["scale"]
    assert torch.allclose(out.metadata["points3D_xyz"], expect, atol=1e-5)
    assert torch.equal(out.metadata["points3D_rgb"], torch.from_numpy(rgb))
