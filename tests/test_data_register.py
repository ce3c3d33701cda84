"""Joint registration (pycolmap) of a textured synthetic pair from raw images only, compared with ground truth."""

import json
import time
from pathlib import Path

import numpy as np
import pytest

from plenoci_ns.data import synth_scenes as S
from plenoci_ns.data.colmap_utils import pose_errors
from plenoci_ns.data.scene_pair import AtomicOutputDir, ScenePair, load_transforms

pycolmap = pytest.importorskip("pycolmap")
from plenoci_ns.data import synth  # noqa: E402
from plenoci_ns.data.register import RegisterOptions, RegistrationError, register_pair  # noqa: E402

# 96x72 is too small for SIFT: a 256x192 variant of a textured pair, 20 + 20 views
SETTINGS = dict(width=256, height=192, spp=36, max_depth=4, n_before=20, n_after=20)


@pytest.fixture(scope="module")
def gt_pair(tmp_path_factory):
    try:
        synth.require_mitsuba()
    except synth.MitsubaUnavailable as e:  # optional extra: pip install -e .[synth] and apt-get install libllvm19
        pytest.skip(f"Mitsuba unavailable: {e}")
    root = tmp_path_factory.mktemp("reg")
    with AtomicOutputDir(root / "gt") as tmp:
        synth.generate_pair(S.make_pair("geometric_move", 0), synth.RenderSettings(**SETTINGS), tmp)
    return root


@pytest.mark.slow
def test_register_recovers_ground_truth_poses(gt_pair, tmp_path):
    gt = gt_pair / "gt"
    stages = []
    t = time.time()
    report = register_pair(gt / "before" / "images", gt / "after" / "images", tmp_path / "pair", RegisterOptions(seed=0), stage=stages.append)
    seconds = time.time() - t
    assert report.camera_mode == "single" and report.fraction("before") == 1.0 and report.fraction("after") == 1.0
    assert [s.split(" ")[0] for s in stages] == ["checking", "feature", "feature", "incremental", "undistorting"]
    pair = ScenePair(tmp_path / "pair")
    pair.validate()
    assert pair.eval_stems() == ["frame_0004", "frame_0009", "frame_0014", "frame_0019"]
    est, ref = [], []
    for cap in ("before", "after"):
        g = {Path(f["file_path"]).stem: np.asarray(f["transform_matrix"]) for f in load_transforms(gt / cap)["frames"]}
        meta = load_transforms(tmp_path / "pair" / cap)
        true_fl = load_transforms(gt / cap)["fl_x"]
        assert meta["w"] == SETTINGS["width"] and abs(meta["fl_x"] - true_fl) / true_fl < 0.01  # shared, recovered focal
        for f in meta["frames"]:
            est.append(np.asarray(f["transform_matrix"]))
            ref.append(g[Path(f["file_path"]).stem])
    err = pose_errors(np.array(est), np.array(ref))
    extent = json.loads((gt / "pair.json").read_text())["world"]["scene_extent_m"]
    print(f"registration {seconds:.1f} s: max rotation error {err['rotation_deg'].max():.3f} deg, "
          f"max centre error {err['translation'].max() * 1000:.1f} mm = {100 * err['translation'].max() / extent:.2f} % of {extent} m")
    assert err["rotation_deg"].max() <= 1.0
    assert err["translation"].max() <= 0.02 * extent
    info = json.loads((tmp_path / "pair" / "pair.json").read_text())
    assert info["registration"]["registered"] == {"before": 20, "after": 20}
    assert (tmp_path / "pair" / "colmap" / "sparse" / "0").is_dir()


@pytest.mark.slow
def test_register_refuses_when_too_few_register(gt_pair, tmp_path):
    import cv2

    gt = gt_pair / "gt"
    noise = tmp_path / "noise"
    noise.mkdir()
    rng = np.random.default_rng(0)
    for i in range(4):  # unrelated images: they cannot register with the scene
        cv2.imwrite(str(noise / f"n{i}.png"), cv2.GaussianBlur(rng.integers(0, 255, (192, 256, 3)).astype(np.uint8), (0, 0), 2))
    with pytest.raises(RegistrationError, match=r"after: 0/4 registered, failed: n0.png, n1.png, n2.png, n3.png"):
        register_pair(gt / "before" / "images", noise, tmp_path / "out", RegisterOptions(max_num_features=2048))
    assert not (tmp_path / "out").exists() and sorted(p.name for p in tmp_path.iterdir()) == ["noise"]


def test_register_validates_before_work(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "x.png").write_bytes(b"not a png")
    (tmp_path / "a" / "y.png").write_bytes(b"not a png")
    (tmp_path / "b").mkdir()
    from plenoci_ns.data.scene_pair import ScenePairError

    with pytest.raises(ScenePairError, match="b: after folder has 0 image"):
        register_pair(tmp_path / "a", tmp_path / "b", tmp_path / "o")
    with pytest.raises(ScenePairError, match=r"x.png: cannot be read"):
        register_pair(tmp_path / "a", tmp_path / "a", tmp_path / "o")
    (tmp_path / "o").mkdir()
    with pytest.raises(FileExistsError, match="--overwrite"):
        register_pair(tmp_path / "a", tmp_path / "a", tmp_path / "o")


def test_camera_mode_from_image_sizes_and_exif():
    from plenoci_ns.data.register import decide_camera_mode

    a, b = (640, 480, ("Canon", "EOS", "35")), (640, 480, ("Sony", "A7", "24"))
    assert decide_camera_mode({"before": [a, a], "after": [a]}, "auto") == "single"
    assert decide_camera_mode({"before": [a, a], "after": [b, b]}, "auto") == "per-capture"
    assert decide_camera_mode({"before": [a, b], "after": [b]}, "auto") == "per-image"
    assert decide_camera_mode({"before": [a, b], "after": [b]}, "single") == "single"


def test_cli_flags_reach_the_registration_options():
    import tyro

    from plenoci_ns.scripts.register import RegisterConfig

    cfg = tyro.cli(RegisterConfig, args=["--before", "b", "--after", "a", "--output-dir", "o", "--camera-mode", "single",
                                         "--matcher", "sequential", "--seed", "3", "--max-num-features", "1024"])
    assert cfg.registration == RegisterOptions(camera_mode="single", matcher="sequential", seed=3, max_num_features=1024)
