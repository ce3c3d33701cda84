"""ns-plenoci-eval: hand-computable scores on tiny fixtures written in the exact scene-pair / diff-output layout."""

import json
import subprocess
import sys

import cv2
import numpy as np
import pytest
import tyro
from PIL import Image

from plenoci_ns.data.scene_pair import make_transforms, write_change_mask, write_transforms
from plenoci_ns.eval.metrics import (
    Counts,
    EvalError,
    binary_counts,
    classification_confusion,
    classification_metrics,
    evaluate,
    evaluate_scene,
    image_metrics,
    pooled_metrics,
    resize_nearest,
)
from plenoci_ns.scripts.eval import EvalConfig, collect_pairs, main

I = 255  # ignore


def _png(path, arr):
    path.parent.mkdir(parents=True, exist_ok=True)
    assert cv2.imwrite(str(path), np.asarray(arr, dtype=np.uint8))


def make_pair(root, gts=None, stems=None, test=None, hw=(4, 4)):
    """<root>/after/{transforms.json, images/, change/}; gts: stem -> GT array (None: no change/ folder)."""
    stems = stems or sorted(gts)
    frames = [{"file_path": f"images/{s}.png", "transform_matrix": np.eye(4)} for s in stems]
    k = dict(fl_x=10.0, fl_y=10.0, cx=hw[1] / 2, cy=hw[0] / 2, w=hw[1], h=hw[0])
    tf = make_transforms(k, frames, test_filenames=[f"images/{s}.png" for s in test] if test is not None else None)
    write_transforms(root / "after" / "transforms.json", tf)
    for s in stems:
        _png(root / "after" / "images" / f"{s}.png", np.full(hw, 128))
    for s, g in (gts or {}).items():
        write_change_mask(root / "after" / "change" / f"{s}.png", np.asarray(g, dtype=np.uint8))
    return root / "after" / "change"


def make_pred(root, binary=None, classes=None, report=None):
    """<root>/masks/{binary,classes}/<stem>.png (+ report.json); binary values bool or 0/255, classes 0/1/2."""
    for s, b in (binary or {}).items():
        b = np.asarray(b)
        _png(root / "masks" / "binary" / f"{s}.png", (b > 0) * 255 if b.max(initial=0) <= 1 else b)
    (root / "masks" / "binary").mkdir(parents=True, exist_ok=True)
    for s, c in (classes or {}).items():
        _png(root / "masks" / "classes" / f"{s}.png", c)
    if report is not None:
        (root / "report.json").write_text(json.dumps(report))
    return root


# ---------------------------------------------------------------------------------------------------------- arrays


def test_resize_nearest_is_pixel_centre_aligned():
    a = np.array([[1, 2], [3, 4]], dtype=np.uint8)
    up = resize_nearest(a, (4, 4))
    assert up.tolist() == [[1, 1, 2, 2], [1, 1, 2, 2], [3, 3, 4, 4], [3, 3, 4, 4]]
    b = np.arange(16, dtype=np.uint8).reshape(4, 4)
    assert resize_nearest(b, (2, 2)).tolist() == [[5, 7], [13, 15]]  # rows/cols floor((i+.5)*2) = 1, 3
    c = np.arange(3, dtype=np.uint8)[None]
    assert resize_nearest(c, (1, 2)).tolist() == [[0, 2]]  # floor(0.75)=0, floor(2.25)=2
    assert resize_nearest(b, (4, 4)) is not b and np.array_equal(resize_nearest(b, (4, 4)), b)
    # the OpenCV convention, for comparison with code that uses cv2.INTER_NEAREST
    assert resize_nearest(b, (2, 2), "floor").tolist() == [[0, 2], [8, 10]]
    assert np.array_equal(resize_nearest(a, (4, 4), "floor"), up)
    r = np.random.default_rng(0).integers(0, 255, (7, 9)).astype(np.uint8)
    for hw in ((3, 4), (11, 13), (14, 18)):
        assert np.array_equal(resize_nearest(r, hw, "floor"), cv2.resize(r, hw[::-1], interpolation=cv2.INTER_NEAREST))
        assert np.array_equal(resize_nearest(r, hw), np.asarray(Image.fromarray(r).resize(hw[::-1], Image.NEAREST)))


def test_binary_counts_skip_ignore_and_image_metrics():
    gt = np.array([[0, 1, 2, I],
                   [0, 0, 1, I]], dtype=np.uint8)
    pred = np.array([[1, 1, 0, 1],
                     [0, 0, 1, 1]], dtype=bool)
    c = binary_counts(gt, pred)
    assert (c.tp, c.fp, c.fn, c.tn) == (2, 1, 1, 2) and c.scored == 6  # the two 255 pixels never count
    m = image_metrics(c)
    assert m["iou"] == pytest.approx(2 / 4) and m["f1"] == pytest.approx(4 / 6)
    assert m["precision"] == pytest.approx(2 / 3) and m["recall"] == pytest.approx(2 / 3)
    # a missed change and a false alarm score 0 under every convention; only empty-vs-empty differs
    for cv in ("zero", "one", "excluded"):
        assert image_metrics(Counts(tp=0, fp=0, fn=5, tn=3), cv)["iou"] == 0.0
        assert image_metrics(Counts(tp=0, fp=2, fn=0, tn=3), cv)["f1"] == 0.0
    e = Counts(tn=9)
    assert image_metrics(e, "zero")["iou"] == 0.0 and image_metrics(e, "one")["f1"] == 1.0
    assert image_metrics(e, "excluded") is None


def test_pooled_differs_from_per_image_mean():
    cs = [Counts(tp=1, fp=0, fn=0, tn=0), Counts(tp=0, fp=0, fn=9, tn=0)]
    assert np.mean([image_metrics(c)["iou"] for c in cs]) == pytest.approx(0.5)
    assert pooled_metrics(cs)["iou"] == pytest.approx(1 / 10)


def test_balanced_accuracy_hand_case():
    gt = np.array([[1, 1, 1, 1, 2, 2],
                   [0, I, 0, 2, 0, 0]], dtype=np.uint8)
    pc = np.array([[1, 1, 1, 2, 2, 0],   # geo: 3 of 4 right; app pixel (0,5) unpredicted -> not scored
                   [2, 1, 0, 1, 0, 0]], dtype=np.uint8)  # (1,3) app predicted geo; (1,0) and (1,1) not GT-changed
    C = classification_confusion(gt, pc)
    assert C.tolist() == [[3, 1], [1, 1]]
    m = classification_metrics(C)
    assert m["geo_recall"] == pytest.approx(3 / 4) and m["app_recall"] == pytest.approx(1 / 2)
    assert m["balanced_accuracy"] == pytest.approx((3 / 4 + 1 / 2) / 2)
    assert m["geo_precision"] == pytest.approx(3 / 4) and m["app_precision"] == pytest.approx(1 / 2)
    only_geo = classification_metrics(np.array([[2, 2], [0, 0]]))
    assert only_geo["balanced_accuracy"] == pytest.approx(0.5) and only_geo["app_recall"] is None
    assert only_geo["app_precision"] == 0.0  # 2 predicted app, none right


# ---------------------------------------------------------------------------------------------------------- scenes


def test_scene_iou_f1_per_image_then_averaged_with_resize_and_ignore(tmp_path):
    g1 = np.zeros((4, 4), np.uint8)
    g1[:2, :2] = 1              # 4 changed px (top-left)
    g1[1, 3] = I                # predicted changed below, but ignored: not a false positive
    g2 = np.zeros((4, 4), np.uint8)
    g2[:, 3] = 2                # 4 changed px (right column)
    gt = make_pair(tmp_path / "pair", {"a": g1, "b": g2})
    pa = np.array([[1, 1], [0, 0]])  # a at half resolution: nearest upscaling marks rows 0-1: tp 4, fp 3 (one ignored)
    pb = np.zeros((4, 4))
    pb[:2, 3] = 1               # tp 2, fn 2
    pb[3, 0] = 1                # fp 1
    pred = make_pred(tmp_path / "out", {"a": pa, "b": pb})
    r = evaluate_scene(pred, gt)
    ia, ib = r["images"]
    assert (ia["tp"], ia["fp"], ia["fn"]) == (4, 3, 0) and ia["scored_px"] == 15
    assert (ib["tp"], ib["fp"], ib["fn"]) == (2, 1, 2) and ib["scored_px"] == 16
    iou = [4 / 7, 2 / 5]
    f1 = [8 / 11, 4 / 7]
    h = r["binary"]["headline"]
    assert h["mIoU"] == pytest.approx(np.mean(iou)) and h["F1"] == pytest.approx(np.mean(f1))
    assert h["precision"] == pytest.approx(np.mean([4 / 7, 2 / 3])) and h["recall"] == pytest.approx(np.mean([1, 0.5]))
    assert r["binary"]["pooled"]["iou"] == pytest.approx(6 / 12) and "not comparable" in r["binary"]["pooled"]["note"]
    assert r["kind"] == "change" and r["missing_predictions"] == []
    assert r["resolution"]["mask_files_wh"] == [[2, 2], [4, 4]] and r["resolution"]["ground_truth_wh"] == [[4, 4]]


def test_ignore_pixels_are_never_scored(tmp_path):
    g = np.full((3, 3), I, np.uint8)
    g[1, 1] = 1
    g[0, 0] = 0
    gt = make_pair(tmp_path / "pair", {"v": g})
    p = np.ones((3, 3))  # everything predicted: 7 of the 9 px are ignore and must not become false positives
    r = evaluate_scene(make_pred(tmp_path / "out", {"v": p}), gt)
    row = r["images"][0]
    assert (row["tp"], row["fp"], row["fn"], row["scored_px"]) == (1, 1, 0, 2)
    assert r["binary"]["headline"]["mIoU"] == pytest.approx(0.5)


def test_missing_prediction_is_an_empty_mask_and_named(tmp_path):
    g = np.zeros((4, 4), np.uint8)
    g[0] = 1
    gt = make_pair(tmp_path / "pair", {"a": g, "b": g})
    pred = make_pred(tmp_path / "out", {"a": g > 0})  # b missing
    r = evaluate_scene(pred, gt)
    assert r["missing_predictions"] == ["b"]
    assert r["images"][1]["missing_prediction"] and r["images"][1]["iou"] == 0.0
    assert r["binary"]["headline"]["mIoU"] == pytest.approx(0.5)  # (1 + 0) / 2, not 1 as when skipped
    assert any("b" in w and "missing" in w for w in r["warnings"])


def test_empty_vs_empty_conventions(tmp_path):
    g = np.zeros((4, 4), np.uint8)
    g[0, :2] = 1
    z = np.zeros((4, 4), np.uint8)
    gt = make_pair(tmp_path / "pair", {"a": g, "e": z, "f": z})
    p = np.zeros((4, 4))
    p[0, :1] = 1                                  # a: IoU 1/2, F1 2/3
    pf = np.zeros((4, 4))
    pf[3, 3] = 1                                  # f: false alarm on empty GT -> 0 in all conventions
    r = evaluate_scene(make_pred(tmp_path / "out", {"a": p, "e": z, "f": pf}), gt)
    assert r["empty_vs_empty"] == ["e"]
    cv = r["binary"]["conventions"]
    assert cv["zero"]["iou"] == pytest.approx((0.5 + 0 + 0) / 3) and cv["zero"]["num_images"] == 3
    assert cv["one"]["iou"] == pytest.approx((0.5 + 1 + 0) / 3)
    assert cv["excluded"]["iou"] == pytest.approx((0.5 + 0) / 2) and cv["excluded"]["num_images"] == 2
    assert cv["one"]["f1"] == pytest.approx((2 / 3 + 1) / 3)
    assert r["binary"]["headline"]["convention"] == "zero" and "MV3DCD" in r["binary"]["headline"]["note"]
    assert r["binary"]["headline"]["mIoU"] == cv["zero"]["iou"]


def test_test_filenames_define_the_evaluation_views(tmp_path):
    g = np.zeros((4, 4), np.uint8)
    g[1, 1] = 2
    gt = make_pair(tmp_path / "pair", {"t1": g, "x": g}, stems=["t1", "x", "y"], test=["t1"])
    r = evaluate_scene(make_pred(tmp_path / "out", {"t1": g > 0, "x": np.zeros((4, 4))}), gt)
    assert [i["stem"] for i in r["images"]] == ["t1"] and "test_filenames" in r["stems_source"]
    assert r["unused_gt_files"] == ["x"] and r["extra_predictions"] == ["x"]
    assert r["binary"]["headline"]["mIoU"] == 1.0
    # a test view without its GT file (while other GT exists) is an error naming the file
    gt2 = make_pair(tmp_path / "pair2", {"t1": g}, stems=["t1", "t2"], test=["t1", "t2"])
    with pytest.raises(EvalError, match=r"t2\.png"):
        evaluate_scene(make_pred(tmp_path / "out2", {"t1": g > 0}), gt2)


def test_gt_may_be_given_as_pair_or_after_and_change_mask_path_is_honoured(tmp_path):
    g = np.zeros((4, 4), np.uint8)
    g[0] = 1
    root = tmp_path / "pair"
    make_pair(root, {"a": g})
    pred = make_pred(tmp_path / "out", {"a": g > 0})
    for form in (root, root / "after", root / "after" / "change"):
        assert evaluate_scene(pred, form)["binary"]["headline"]["mIoU"] == 1.0
    # a frame's change_mask_path (scene-pair spec) points elsewhere: ScenePair.change_mask_path is used
    tf = json.loads((root / "after" / "transforms.json").read_text())
    tf["frames"][0]["change_mask_path"] = "labels/a_gt.png"
    (root / "after" / "transforms.json").write_text(json.dumps(tf))
    g2 = np.zeros((4, 4), np.uint8)
    g2[:2] = 1                                    # 8 px; prediction covers 4 of them
    write_change_mask(root / "after" / "labels" / "a_gt.png", g2)
    assert evaluate_scene(pred, root)["binary"]["headline"]["mIoU"] == pytest.approx(0.5)


def test_classification_in_a_scene_and_fallback_from_geo_app_masks(tmp_path):
    g = np.zeros((2, 4), np.uint8)
    g[0] = [1, 1, 2, 2]
    gt = make_pair(tmp_path / "pair", {"v": g}, hw=(2, 4))
    cls = np.array([[1, 2, 2, 0], [0, 0, 0, 0]], np.uint8)
    r = evaluate_scene(make_pred(tmp_path / "out", {"v": cls > 0}, {"v": cls}), gt)
    c = r["classification"]
    assert c["confusion"]["matrix"] == [[1, 1], [0, 1]] and c["coverage"] == pytest.approx(3 / 4)
    assert c["balanced_accuracy"] == pytest.approx((0.5 + 1.0) / 2)
    assert c["geo_precision"] == 1.0 and c["app_precision"] == pytest.approx(0.5)
    # same prediction as masks/geometric + masks/appearance (no classes/) gives the same numbers
    out2 = make_pred(tmp_path / "out2", {"v": cls > 0})
    _png(out2 / "masks" / "geometric" / "v.png", (cls == 1) * 255)
    _png(out2 / "masks" / "appearance" / "v.png", (cls == 2) * 255)
    r2 = evaluate_scene(out2, gt)
    assert r2["classification"]["source"].startswith("masks/geometric")
    assert r2["classification"]["confusion"] == c["confusion"]
    r3 = evaluate_scene(make_pred(tmp_path / "out3", {"v": cls > 0}), gt)
    assert r3["classification"]["available"] is False


def test_false_positive_rate_on_no_change_pairs(tmp_path):
    # (a) no change/ folder: the default split of after/ gives the views (every 5th: stem 'v4'); GT = zeros
    stems = [f"v{i}" for i in range(5)]
    gt = make_pair(tmp_path / "pair", None, stems=stems, hw=(4, 5))
    p = np.zeros((4, 5), np.uint8)
    p[0, :2] = 1
    p[1, 0] = 2
    r = evaluate_scene(make_pred(tmp_path / "out", {"v4": p > 0}, {"v4": p}), gt)
    assert r["kind"] == "no-change" and r["binary"] is None and [i["stem"] for i in r["images"]] == ["v4"]
    f = r["false_positive_rate"]
    assert f["binary_pct"] == pytest.approx(100 * 3 / 20)
    assert f["geo_pct"] == pytest.approx(100 * 2 / 20) and f["app_pct"] == pytest.approx(100 * 1 / 20)
    # (b) all-zero GT with ignore pixels: they are not scored
    z = np.zeros((4, 5), np.uint8)
    z[3] = I
    gt_b = make_pair(tmp_path / "pair_b", {"v4": z})
    p_b = np.zeros((4, 5), np.uint8)
    p_b[3] = 1          # only on ignore: no false positive
    p_b[0, 0] = 2
    r = evaluate_scene(make_pred(tmp_path / "out_b", {"v4": p_b > 0}, {"v4": p_b}), gt_b)
    f = r["false_positive_rate"]
    assert f["scored_px"] == 15 and f["binary_pct"] == pytest.approx(100 / 15)
    assert f["geo_pct"] == 0.0 and f["app_pct"] == pytest.approx(100 / 15)


def test_multi_scene_aggregate_is_equal_weight(tmp_path):
    g = np.zeros((4, 4), np.uint8)
    g[0] = 1
    half = np.zeros((4, 4))
    half[0, :2] = 1  # IoU 0.5
    gt1 = make_pair(tmp_path / "p1", {"a": g})
    pr1 = make_pred(tmp_path / "o1", {"a": g > 0})                                # scene mIoU 1
    gt2 = make_pair(tmp_path / "p2", {"a": g, "b": g, "c": g})
    pr2 = make_pred(tmp_path / "o2", {"a": half, "b": half, "c": half})           # scene mIoU 0.5
    gt3 = make_pair(tmp_path / "p3", None, stems=[f"v{i}" for i in range(5)])
    pr3 = make_pred(tmp_path / "o3", {"v4": half})
    res = evaluate([(pr1, gt1), (pr2, gt2), (pr3, gt3)])
    agg = res["aggregate"]
    assert agg["binary"]["headline"]["mIoU"] == pytest.approx(0.75)  # not (1 + 3 * 0.5) / 4 pooled over images
    assert agg["binary"]["headline"]["num_scenes"] == 2 and agg["no_change_scenes"] == ["p3"]
    assert agg["false_positive_rate"]["binary_pct"] == pytest.approx(100 * 2 / 16)


def test_report_json_is_copied_and_resolution_recorded(tmp_path):
    g = np.zeros((4, 4), np.uint8)
    g[0] = 1
    gt = make_pair(tmp_path / "pair", {"a": g})
    rep = {"thresholds": {"tau_inst": 0.3}, "thresholds_source": "global preset", "feature_backend": "fallback:x",
           "mask_source": "render", "resolution": [2, 2]}
    r = evaluate_scene(make_pred(tmp_path / "out", {"a": np.ones((2, 2))}, report=rep), gt)
    assert r["thresholds"] == {"tau_inst": 0.3} and r["thresholds_source"] == "global preset"
    assert r["resolution"]["masks_produced_at"] == [2, 2] and r["resolution"]["source"] == "report.json"
    assert r["prediction_report"] == rep and not r["warnings"]
    rep["resolution"] = [8, 8]
    r = evaluate_scene(make_pred(tmp_path / "out2", {"a": np.ones((2, 2))}, report=rep), gt)
    assert any("differs" in w for w in r["warnings"])


def test_clear_errors(tmp_path):
    g = np.zeros((4, 4), np.uint8)
    gt = make_pair(tmp_path / "pair", {"a": g})
    with pytest.raises(EvalError, match=r"nope.*not found.*ns-plenoci-diff"):
        evaluate_scene(tmp_path / "nope", gt)
    (tmp_path / "empty_out").mkdir()
    with pytest.raises(EvalError, match=r"masks/binary not found.*--output"):
        evaluate_scene(tmp_path / "empty_out", gt)
    pred = make_pred(tmp_path / "out", {"a": g})
    with pytest.raises(EvalError, match=r"use --pred"):
        evaluate_scene(pred / "masks" / "binary", gt)
    with pytest.raises(EvalError, match=r"nowhere/after/change not found.*--gt <pair>/after/change"):
        evaluate_scene(pred, tmp_path / "nowhere" / "after" / "change")
    _png(pred / "masks" / "binary" / "a.png", np.eye(4))  # 0/1 instead of 0/255
    with pytest.raises(EvalError, match=r"a\.png.*0/1.*255"):
        evaluate_scene(pred, gt)
    bad = tmp_path / "badgt"
    _png(bad / "a.png", np.full((4, 4), 7))
    with pytest.raises(EvalError, match=r"a\.png.*values \[7\]"):
        evaluate_scene(make_pred(tmp_path / "out3", {"a": g}), bad)
    with pytest.raises(EvalError, match="one --gt per --pred"):
        collect_pairs(EvalConfig(pred=[pred], gt=[]))
    with pytest.raises(EvalError, match="exactly one ':'"):
        collect_pairs(EvalConfig(pairs=["a:b:c"]))


def test_headline_and_pooled_match_torchmetrics_zero_division_0(tmp_path):
    """The MV3DCD/OSCD code scores with torchmetrics (zero_division=0); ours must agree image by image."""
    tm = pytest.importorskip("torchmetrics.classification")
    import torch

    rng = np.random.default_rng(0)
    gts, preds = {}, {}
    for i in range(6):
        g = (rng.random((12, 16)) < 0.3).astype(np.uint8) * rng.integers(1, 3, (12, 16)).astype(np.uint8)
        g[rng.random((12, 16)) < 0.1] = I
        p = rng.random((6, 8)) < 0.3                     # half resolution
        if i == 4:
            g[g != I] = 0
            p[:] = False                                 # empty vs empty
        if i == 5:
            p[:] = False                                 # missed change
        gts[f"v{i}"], preds[f"v{i}"] = g, p
    r = evaluate_scene(make_pred(tmp_path / "out", preds), make_pair(tmp_path / "pair", gts, hw=(12, 16)))
    pooled = {k: cls(ignore_index=255, zero_division=0) for k, cls in
              (("iou", tm.BinaryJaccardIndex), ("f1", tm.BinaryF1Score), ("precision", tm.BinaryPrecision),
               ("recall", tm.BinaryRecall))}
    for row in r["images"]:
        g = gts[row["stem"]].astype(np.int64)
        tgt = torch.from_numpy(np.where(g == I, 255, g > 0).astype(np.int64))
        prd = torch.from_numpy(resize_nearest(preds[row["stem"]], g.shape).astype(np.float32))
        for k, m in pooled.items():
            one = type(m)(ignore_index=255, zero_division=0)
            assert row[k] == pytest.approx(float(one(prd, tgt)), abs=1e-6), (row["stem"], k)
            m.update(prd, tgt)
    for k, m in pooled.items():
        assert r["binary"]["pooled"][k] == pytest.approx(float(m.compute()), abs=1e-6)
    assert r["empty_vs_empty"] == ["v4"]


# ---------------------------------------------------------------------------------------------------------- CLI


def test_cli_end_to_end(tmp_path, capsys):
    g = np.zeros((4, 4), np.uint8)
    g[:2, :2] = 1
    g[2:, 2:] = 2
    gt = make_pair(tmp_path / "scene", {"a": g, "b": np.zeros((4, 4), np.uint8)})
    cls = g.copy()
    cls[3, 3] = 1
    pred = make_pred(tmp_path / "out", {"a": cls > 0}, {"a": cls}, report={"resolution": [4, 4], "thresholds": {}})
    cfg = tyro.cli(EvalConfig, args=["--pred", str(pred), "--gt", str(gt), "--per-image"])
    res = main(cfg)
    text = capsys.readouterr().out
    assert "Binary change detection" in text and "scene" in text and "MV3DCD" in text
    saved = json.loads((pred / "eval.json").read_text())
    assert saved["scenes"][0]["missing_predictions"] == ["b"] == res["scenes"][0]["missing_predictions"]
    assert saved["scenes"][0]["binary"]["headline"]["mIoU"] == pytest.approx((1.0 + 0.0) / 2)
    assert saved["scenes"][0]["classification"]["balanced_accuracy"] == pytest.approx((1 + 3 / 4) / 2)
    assert "protocol" in saved and saved["scenes"][0]["resolution"]["masks_produced_at"] == [4, 4]
    # the installed-style entry point, several scenes, a pairs file, an explicit --out
    lst = tmp_path / "scenes.txt"
    lst.write_text(f"# two scenes\n{pred} {gt}\n{pred}:{tmp_path / 'scene'}\n")
    out = tmp_path / "agg" / "eval.json"
    p = subprocess.run([sys.executable, "-m", "plenoci_ns.scripts.eval", "--pairs-file", str(lst), "--out", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    agg = json.loads(out.read_text())
    assert [s["name"] for s in agg["scenes"]] == ["scene", "scene#2"]
    assert agg["aggregate"]["binary"]["headline"]["mIoU"] == pytest.approx(0.5)
    p = subprocess.run([sys.executable, "-m", "plenoci_ns.scripts.eval", "--pred", str(tmp_path / "missing"),
                        "--gt", str(gt)], capture_output=True, text=True, timeout=120)
    assert p.returncode == 1 and "not found" in p.stderr and "Traceback" not in p.stderr
