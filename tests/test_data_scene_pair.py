"""The scene-pair layout module: splits, validation errors, masks, atomic output."""

import json

import numpy as np
import pytest

from plenoci_ns.data.scene_pair import (
    AtomicOutputDir,
    ScenePair,
    ScenePairError,
    default_split,
    load_transforms,
    make_transforms,
    read_change_mask,
    split_of,
    write_change_mask,
    write_transforms,
)

K = dict(fl_x=50.0, fl_y=50.0, cx=32.0, cy=24.0, w=64, h=48)


def _frames(n, prefix="images/f"):
    return [{"file_path": f"{prefix}{i:03d}.png", "transform_matrix": np.eye(4)} for i in range(n)]


def test_default_split_every_fifth_starting_with_fifth():
    names = [f"images/{i:03d}.png" for i in range(23)][::-1]  # unsorted input
    train, test = default_split(names)
    assert test == ["images/004.png", "images/009.png", "images/014.png", "images/019.png"]
    assert len(train) == 19 and not set(train) & set(test)
    assert train == sorted(train)
    assert default_split([f"{i}.png" for i in range(4)])[1] == []


def test_default_split_sorts_by_file_name_not_folder():
    train, test = default_split(["b/a4.png", "a/a0.png", "a/a2.png", "b/a3.png", "a/a1.png", "z/a5.png"])
    assert test == ["b/a4.png"]


def test_split_of_honours_lists_and_rest(tmp_path):
    meta = make_transforms(K, _frames(7))
    assert split_of(meta)[1] == ["images/f004.png"]
    meta["test_filenames"] = ["images/f001.png"]
    train, test = split_of(meta, tmp_path)
    assert test == ["images/f001.png"] and len(train) == 6
    meta["train_filenames"] = ["images/f000.png", "images/f001.png"]
    with pytest.raises(ScenePairError, match="both"):
        split_of(meta, tmp_path)
    meta = make_transforms(K, _frames(3), test_filenames=["images/nope.png"])
    with pytest.raises(ScenePairError, match="no frame's file_path"):
        split_of(meta, tmp_path)


def test_load_transforms_errors_name_the_file(tmp_path):
    p = tmp_path / "transforms.json"
    with pytest.raises(ScenePairError, match="not found"):
        load_transforms(p)
    p.write_text("{not json")
    with pytest.raises(ScenePairError, match=str(p)):
        load_transforms(p)
    p.write_text(json.dumps({"frames": []}))
    with pytest.raises(ScenePairError, match="non-empty 'frames'"):
        load_transforms(p)
    bad = make_transforms(K, _frames(2))
    bad["frames"][1]["transform_matrix"] = (np.eye(4) * 2).tolist()
    write_transforms(p, bad)
    with pytest.raises(ScenePairError, match=r"frames\[1\].*rigid"):
        load_transforms(p)
    nok = make_transforms(K, _frames(2))
    del nok["fl_y"]
    write_transforms(p, nok)
    with pytest.raises(ScenePairError, match="fl_y"):
        load_transforms(p)
    ok = make_transforms(K, _frames(2))
    write_transforms(p, ok)
    assert load_transforms(tmp_path)["w"] == 64  # a folder means its transforms.json


def test_per_frame_intrinsics_are_accepted(tmp_path):
    frames = [dict(f, **K) for f in _frames(3)]
    meta = make_transforms({}, frames)
    write_transforms(tmp_path / "transforms.json", meta)
    assert "fl_x" not in load_transforms(tmp_path / "transforms.json")
    with pytest.raises(ValueError, match="neither shared"):
        make_transforms({}, _frames(2))


def test_change_mask_roundtrip_and_validation(tmp_path):
    m = np.zeros((6, 8), np.uint8)
    m[1, 1], m[2, 2], m[3, 3] = 1, 2, 255
    write_change_mask(tmp_path / "m.png", m)
    assert np.array_equal(read_change_mask(tmp_path / "m.png"), m)
    import cv2

    cv2.imwrite(str(tmp_path / "bin.png"), (m > 0).astype(np.uint8) * 128)
    with pytest.raises(ScenePairError, match="values"):
        read_change_mask(tmp_path / "bin.png")
    cv2.imwrite(str(tmp_path / "rgb.png"), np.zeros((6, 8, 3), np.uint8))
    with pytest.raises(ScenePairError, match="single-channel"):
        read_change_mask(tmp_path / "rgb.png")
    with pytest.raises(ValueError):
        write_change_mask(tmp_path / "x.png", m + 3)


def test_atomic_output_dir(tmp_path):
    out = tmp_path / "pair"
    with pytest.raises(RuntimeError):
        with AtomicOutputDir(out) as tmp:
            (tmp / "a").write_text("1")
            raise RuntimeError("boom")
    assert not out.exists() and list(tmp_path.iterdir()) == []
    with AtomicOutputDir(out) as tmp:
        (tmp / "a").write_text("1")
    assert (out / "a").read_text() == "1"
    with pytest.raises(FileExistsError, match="--overwrite"):
        AtomicOutputDir(out)
    with AtomicOutputDir(out, overwrite=True) as tmp:
        (tmp / "b").write_text("2")
    assert sorted(p.name for p in out.iterdir()) == ["b"]
    assert [p.name for p in tmp_path.iterdir()] == ["pair"]


def test_scene_pair_eval_stems_and_masks(tmp_path):
    for cap in ("before", "after"):
        frames = _frames(11, "images/")
        write_transforms(tmp_path / cap / "transforms.json", make_transforms(K, frames))
    pair = ScenePair(tmp_path)
    assert pair.eval_stems() == ["004", "009"]
    assert pair.change_mask_path("004") == tmp_path / "after" / "change" / "004.png"
    assert not pair.has_change_gt()
    with pytest.raises(ScenePairError, match="not found"):
        pair.validate()
    for s in pair.eval_stems():
        write_change_mask(pair.change_mask_path(s), np.zeros((48, 64), np.uint8))
    assert pair.has_change_gt()
