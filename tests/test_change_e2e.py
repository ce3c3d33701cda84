"""ns-plenoci-diff end to end on CPU: generate a scene pair, train plenoci-splat on both captures, diff, evaluate.

The pair (``plenoci_ns.splat.synthetic``, ground-truth Gaussians rendered by the reference renderer): a plane and
three boxes; in the after capture box 1 has moved (geometric) and box 2 is repainted (appearance); before and after
are captured on different trajectories. A third capture of the unchanged scene gives the no-change pair
(false-positive protocol). Models are trained with classical masks (no ground truth: not an oracle).
"""

from __future__ import annotations

import json
import re
import shutil
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from plenoci_ns.change.gating import FIT_MIN_ANCHOR_FRACTION
from plenoci_ns.splat.synthetic import BOXES_AFTER, BOXES_BEFORE, write_ground_truth

pytestmark = pytest.mark.slow

STEPS = 400


def _train(cap: Path, out: Path) -> Path:
    from plenoci_ns.splat.config import tiny_trainer_config, train

    return train(tiny_trainer_config(cap, out, STEPS))


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    from plenoci_ns.splat.synthetic import write_box_capture

    torch.set_num_threads(2)
    root = tmp_path_factory.mktemp("e2e")
    t0 = time.time()
    kw = dict(n_views=20, width=64, height=48)
    before = write_box_capture(root / "pair" / "before", boxes=BOXES_BEFORE, seed=0, **kw)
    after = write_box_capture(root / "pair" / "after", boxes=BOXES_AFTER, seed=1, phase=0.13, radius=2.8,
                              elevation_deg=38.0, **kw)
    write_box_capture(root / "same" / "before", boxes=BOXES_BEFORE, seed=0, **kw)
    same_after = write_box_capture(root / "same" / "after", boxes=BOXES_BEFORE, seed=2, phase=0.13, radius=2.8,
                                   elevation_deg=38.0, **kw)
    write_ground_truth(root / "pair" / "after", before, after)
    # the no-change pair has an all-zero change/ folder (scored by false-positive rate)
    (root / "same" / "after" / "change").mkdir()
    for name in same_after["test"]:
        cv2.imwrite(str(root / "same" / "after" / "change" / Path(name).name), np.zeros((48, 64), np.uint8))
    runs = {
        "before": _train(root / "pair" / "before", root / "outputs"),
        "after": _train(root / "pair" / "after", root / "outputs"),
        "same_after": _train(root / "same" / "after", root / "outputs"),
    }
    print(f"\ne2e: 4 captures + 3 trainings in {time.time() - t0:.0f} s")
    return root, runs


def _diff(before, after, out, **kw):
    from plenoci_ns.change.features import FeatureConfig
    from plenoci_ns.change.run import DiffCommandConfig, run_diff

    cfg = DiffCommandConfig(before=before, after=after, output=out, device="cpu",
                            features=FeatureConfig(backend="fallback", device="cpu"), **kw)
    return run_diff(cfg)


def test_diff_detects_and_classifies(pair):
    from plenoci_ns.eval.metrics import evaluate_scene

    root, runs = pair
    t0 = time.time()
    out = _diff(runs["before"], runs["after"], root / "diff")
    seconds = time.time() - t0
    for sub in ("binary", "geometric", "appearance", "classes"):
        assert len(list((out / "masks" / sub).glob("*.png"))) == 4
    assert len(list((out / "overlays").glob("*.png"))) == 4
    report = json.loads((out / "report.json").read_text())
    assert report["thresholds_source"] == "global preset"
    assert report["feature_backend"]["name"].startswith("fallback:")
    assert report["oracle"] is False
    # the renderer that ran is recorded, not only the "auto" that was asked for (on CPU: the compiled backend)
    assert report["render_backend"]["requested"] == "auto"
    assert set(report["render_backend"]["used"]) == {"cpu"} and report["render_backend"]["build_failures"] == {}
    # each model's occupancy gates, as gating applied them (anchor fraction, scale, tau_anc), also in report.md
    occ = report["occupancy_gates"]
    assert [o["model"] for o in occ] == ["before", "after"]
    for o, n in zip(occ, report["n_gaussians"]):
        assert 0 < o["anchors"] <= o["counted_primitives"] <= n and 0 < o["anchor_fraction"] <= 1
        assert abs(o["tau_anc"] - report["thresholds"]["tau_anc"] * o["gate_scale"]) < 1e-12
        assert o["below_fit_range"] == (o["anchor_fraction"] < FIT_MIN_ANCHOR_FRACTION)
    assert "occupancy gates: before f_t" in (out / "report.md").read_text()
    ev = evaluate_scene(out, root / "pair" / "after" / "change")
    miou = ev["binary"]["headline"]["mIoU"]
    cls = ev["classification"]
    print(f"\ne2e diff: {seconds:.1f} s; binary mIoU {miou:.3f} F1 {ev['binary']['headline']['F1']:.3f}; "
          f"balanced accuracy {cls.get('balanced_accuracy')}, geo P/R {cls.get('geo_precision')}/{cls.get('geo_recall')}, "
          f"app P/R {cls.get('app_precision')}/{cls.get('app_recall')}")
    assert miou >= 0.5
    # the moved box (GT class 1) comes out geometric, the repainted box (GT class 2) appearance: per-class recall
    # over the pixels changed in both ground truth and prediction
    assert cls["geo_recall"] >= 0.8 and cls["app_recall"] >= 0.8, cls
    assert cls["balanced_accuracy"] >= 0.8
    changes = json.loads((out / "changes.json").read_text())["changes"]
    assert {c["class"] for c in changes} == {"geometric", "appearance"}, changes
    ply = (out / "changed_gaussians.ply").read_bytes()
    assert ply.startswith(b"ply\nformat binary_little_endian 1.0\n") and b"property uchar change_class" in ply


def test_no_change_pair_has_low_false_positive_rate(pair):
    from plenoci_ns.eval.metrics import evaluate_scene

    root, runs = pair
    # same/before is the same capture as pair/before (same seed and scene), so its model serves both pairs
    out = _diff(runs["before"], runs["same_after"], root / "diff_same")
    ev = evaluate_scene(out, root / "same" / "after" / "change")
    fpr = ev["false_positive_rate"]["binary_pct"]
    print(f"\nno-change pair: FPR {fpr:.4f} % of pixels")
    assert fpr <= 0.1


def test_same_inputs_same_masks(pair):
    """Determinism; the second run goes through the Python API plenoci_ns.change.diff(...)."""
    from plenoci_ns.change import diff
    from plenoci_ns.change.features import FeatureConfig

    root, runs = pair
    a = _diff(runs["before"], runs["after"], root / "det_a")
    b = diff(runs["before"], runs["after"], root / "det_b", device="cpu",
             features=FeatureConfig(backend="fallback", device="cpu"))
    assert b == root / "det_b" and (b / "report.json").is_file()
    for f in sorted((a / "masks" / "classes").glob("*.png")):
        assert np.array_equal(cv2.imread(str(f), cv2.IMREAD_UNCHANGED),
                              cv2.imread(str(b / "masks" / "classes" / f.name), cv2.IMREAD_UNCHANGED))


def test_bad_inputs_fail_before_work_and_touch_nothing(pair, tmp_path):
    from plenoci_ns.change.run import DiffInputError

    root, runs = pair
    # existing output without --overwrite
    existing = tmp_path / "existing"
    existing.mkdir()
    (existing / "keep.txt").write_text("mine")
    with pytest.raises(DiffInputError, match="--overwrite"):
        _diff(runs["before"], runs["after"], existing)
    assert (existing / "keep.txt").read_text() == "mine" and len(list(existing.iterdir())) == 1
    # missing checkpoint
    with pytest.raises(DiffInputError, match="no such file"):
        _diff(tmp_path / "nope" / "config.yml", runs["after"], tmp_path / "o1")
    # a checkpoint of another method
    other = tmp_path / "other"
    shutil.copytree(runs["before"].parent, other)
    txt = (other / "config.yml").read_text().replace("method_name: plenoci-splat", "method_name: splatfacto")
    (other / "config.yml").write_text(txt)
    with pytest.raises(DiffInputError, match="not plenoci-splat"):
        _diff(other / "config.yml", runs["after"], tmp_path / "o2")
    # a corrupted checkpoint
    bad = tmp_path / "bad"
    shutil.copytree(runs["before"].parent, bad)
    ck = sorted((bad / "nerfstudio_models").glob("*.ckpt"))[-1]
    ck.write_bytes(ck.read_bytes()[:1000])
    with pytest.raises(DiffInputError, match="corrupted"):
        _diff(bad / "config.yml", runs["after"], tmp_path / "o3")
    # models in different frames (the world-frame record says so)
    moved = tmp_path / "frame"
    shutil.copytree(runs["before"].parent, moved)
    ck = sorted((moved / "nerfstudio_models").glob("*.ckpt"))[-1]
    state = torch.load(ck, map_location="cpu", weights_only=False)
    state["plenoci"]["world_frame"]["scale"] = state["plenoci"]["world_frame"]["scale"] * 1.5
    torch.save(state, ck)
    with pytest.raises(DiffInputError, match="not in one frame"):
        _diff(moved / "config.yml", runs["after"], tmp_path / "o4")
    # the before capture is gone: its training views are needed (EvidenceConfig.min_other_views)
    gone = tmp_path / "gone"
    shutil.copytree(runs["before"].parent, gone)
    txt = (gone / "config.yml").read_text()
    txt, n = re.subn(r"(\n\s*- )before\n", r"\1before_moved_away\n", txt)  # every copy of the capture path
    assert n >= 2
    (gone / "config.yml").write_text(txt)
    rec = json.loads((gone / "plenoci_world_frame.json").read_text())  # the path training recorded, tried next
    rec["capture"] = rec["capture"] + "_moved_away"
    (gone / "plenoci_world_frame.json").write_text(json.dumps(rec))
    with pytest.raises(DiffInputError, match="before_moved_away"):
        _diff(gone / "config.yml", runs["after"], tmp_path / "o5")
    for o in ("o1", "o2", "o3", "o4", "o5"):
        assert not (tmp_path / o).exists()


def test_grid_search_is_reported_as_tuned_and_not_worse(pair):
    from plenoci_ns.eval.metrics import evaluate_scene

    root, runs = pair
    gt = root / "pair" / "after" / "change"
    preset = evaluate_scene(_diff(runs["before"], runs["after"], root / "grid_preset"), gt)
    out = _diff(runs["before"], runs["after"], root / "grid", grid_search=True, gt=gt)
    report = json.loads((out / "report.json").read_text())
    assert report["thresholds_source"].startswith("tuned on this scene")
    assert report["grid_search"] and len(report["grid_search"]) > 10
    tuned = evaluate_scene(out, gt)
    a, b = preset["binary"]["headline"]["mIoU"], tuned["binary"]["headline"]["mIoU"]
    print(f"\ngrid search: preset mIoU {a:.3f}, tuned mIoU {b:.3f}, thresholds {report['thresholds']}")
    assert b >= a - 1e-6  # the preset's values are on the grid


def test_grid_search_scores_the_masks_it_writes_with_the_trim(pair, tmp_path):
    """With the per-Gaussian trim an instance is marked in part. The per-scene grid search must score exactly the
    masks the diff then writes (grid.scoring_models), not the whole instances' coverage. A large trim_colour makes
    the trim take Gaussians out of the changed boxes here."""
    from plenoci_ns.change.gating import PRESET_PATH
    from plenoci_ns.eval.metrics import evaluate_scene

    root, runs = pair
    gt = root / "pair" / "after" / "change"
    preset = tmp_path / "trim.yaml"
    preset.write_text(re.sub(r"\n  trim_colour: [0-9.]+ ", "\n  trim_colour: 3.0 ", PRESET_PATH.read_text()))
    assert "trim_colour: 3.0 " in preset.read_text()
    out = _diff(runs["before"], runs["after"], root / "grid_trim", grid_search=True, gt=gt, thresholds=preset)
    report = json.loads((out / "report.json").read_text())
    th = report["thresholds"]
    assert th["trim_colour"] == 3.0
    changes = json.loads((out / "changes.json").read_text())["changes"]
    assert sum(e[s].get("n_trimmed", 0) for e in changes for s in ("before", "after") if s in e) > 0
    row = next(r for r in report["grid_search"] if "miou" in r and r["tau_inst"] == th["tau_inst"]
               and r["tau_anc"] == th["tau_anc"])
    written = evaluate_scene(out, gt)["binary"]["headline"]["mIoU"]
    print(f"\ngrid search with the trim: scored {row['miou']:.4f}, written masks {written:.4f}")
    assert abs(row["miou"] - written) < 2e-3


def test_baselines_run_in_the_same_harness(pair):
    from plenoci_ns.eval.metrics import evaluate_scene

    root, runs = pair
    rows = {}
    for method in ("pairwise2d", "primitive"):
        out = _diff(runs["before"], runs["after"], root / f"base_{method}", method=method)
        report = json.loads((out / "report.json").read_text())
        assert report["method"] == method
        ev = evaluate_scene(out, root / "pair" / "after" / "change")
        same = evaluate_scene(_diff(runs["before"], runs["same_after"], root / f"base_same_{method}", method=method),
                              root / "same" / "after" / "change")
        rows[method] = (ev["binary"]["headline"]["mIoU"], same["false_positive_rate"]["binary_pct"])
        assert len(list((out / "masks" / "binary").glob("*.png"))) == 4
    print("\nbaselines (mIoU, no-change FPR %):", rows)
    for miou, fpr in rows.values():
        assert 0.0 <= miou <= 1.0 and 0.0 <= fpr <= 100.0


# --- ns-plenoci-calibrate and ns-plenoci-eval --diagnose on the same trained models ---------------------------


@pytest.fixture(scope="module")
def calibrated(pair):
    """The box pair and the no-change pair as a two-pair calibration split, runs laid out as score_pairs writes
    them (<runs>/<pair>_<capture>/plenoci-splat/<ts>/config.yml); calibrated once."""
    from plenoci_ns.scripts.calibrate import CalibrateConfig, main

    root, runs = pair
    split = root / "calib_split"
    split.mkdir()
    (split / "box").symlink_to(root / "pair", target_is_directory=True)
    (split / "same").symlink_to(root / "same", target_is_directory=True)
    rdir = root / "calib_runs"
    for name, cap, run in (("box", "before", runs["before"]), ("box", "after", runs["after"]),
                           ("same", "before", runs["before"]), ("same", "after", runs["same_after"])):
        d = rdir / f"{name}_{cap}" / "plenoci-splat"
        d.mkdir(parents=True)
        (d / run.parent.name).symlink_to(run.parent, target_is_directory=True)
    from plenoci_ns.change.features import FeatureConfig

    cfg = CalibrateConfig(pairs=split, runs=rdir, output=root / "calib" / "preset.yaml", work=root / "calib" / "work",
                          n_sample_views=8, device="cpu", features=FeatureConfig(backend="fallback", device="cpu"))
    t0 = time.time()
    out = main(cfg)
    print(f"\ncalibrate (2 pairs, 2 diffs + grid): {time.time() - t0:.1f} s")
    return root, runs, cfg, out


def test_calibrate_writes_a_preset_the_diff_loads(calibrated):
    import yaml

    from plenoci_ns.change.detect import load_threshold_preset
    from plenoci_ns.scripts.calibrate import CalibrateError, main

    root, runs, cfg, out = calibrated
    doc = yaml.safe_load(out.read_text())
    prov = doc["provenance"]
    for k in ("split", "pairs", "seed", "model_settings", "date", "score", "global_preset_score", "departures",
              "leave_one_pair_out"):
        assert prov.get(k) is not None, k
    assert prov["pairs"] == ["box", "same"] and prov["model_settings"]["box"]["before"]["steps"] == STEPS
    assert set(doc["plenoci"]) == {"tau2", "temperature"}
    th = load_threshold_preset(out)
    assert th.to_dict() == doc["thresholds"]
    s, g = prov["score"], prov["global_preset_score"]
    print(f"\ncalibrated {doc['thresholds']} {doc['plenoci']}: {s}; global preset {g}")
    # the global preset's values are on the grid: the fit cannot score below it (same objective)
    if g["fpr_pct"] is not None and g["fpr_pct"] <= cfg.max_fpr_pct:
        assert s["miou"] >= g["miou"] - 1e-9
    # the diff loads it: thresholds, PlenoCI overrides and provenance land in report.json
    d = _diff(runs["before"], runs["after"], root / "diff_calibrated", thresholds=out, n_sample_views=8)
    rep = json.loads((d / "report.json").read_text())
    assert rep["thresholds"] == doc["thresholds"]
    assert rep["plenoci"]["tau2"] == doc["plenoci"]["tau2"]
    assert rep["plenoci"]["temperature"] == doc["plenoci"]["temperature"]
    assert rep["thresholds_provenance"]["pairs"] == ["box", "same"]
    assert (d / "evidence.pt").is_file()
    from plenoci_ns.change.evidence import load_evidence

    saved = load_evidence(d / "evidence.pt")  # each primitive's count of the other capture's training views
    assert [int(v.shape[0]) for v in saved.other_views] == list(saved.n_gaussians)
    assert float((saved.other_views[0] > 0).float().mean()) > 0.5  # one room seen by both trajectories
    assert 0.0 < doc["instance_check"]["max_largest_share"] <= 1.0
    assert f"{100 * doc['instance_check']['max_largest_share']:.0f} %" in rep["instance_path"][0]["reason"]
    # the fit scores what the diff writes (gating + grouping, the same collapse check): the calibrated score of the
    # box pair is ns-plenoci-eval's on the diff made with the calibrated preset
    from plenoci_ns.eval.metrics import evaluate_scene

    ev = evaluate_scene(d, root / "pair" / "after" / "change")
    fit = prov["score_per_pair"]["box"]
    print(f"calibrated box pair: fit {fit}, diff + eval mIoU {ev['binary']['headline']['mIoU']:.4f} "
          f"bal. acc. {ev['classification'].get('balanced_accuracy')}")
    assert abs(ev["binary"]["headline"]["mIoU"] - fit["miou"]) < 0.01
    if fit["balanced_accuracy"] is not None:
        assert abs(ev["classification"]["balanced_accuracy"] - fit["balanced_accuracy"]) < 0.01
    with pytest.raises(CalibrateError, match="--overwrite"):
        main(cfg)
    # bad input fails before any work and names the pair
    import dataclasses

    with pytest.raises(CalibrateError, match="pair box"):
        main(dataclasses.replace(cfg, runs=root / "nowhere", output=root / "calib" / "other.yaml"))
    assert not (root / "calib" / "other.yaml").exists()


def test_diagnose_numbers_are_consistent(calibrated):
    """The diagnosis's counts agree with ns-plenoci-eval's and with a direct computation of the edge rays."""
    from plenoci_ns.change.evidence import EvidenceConfig, displace_towards_foreground
    from plenoci_ns.change.run import _run_ref, eval_and_sample_cameras, load_model
    from plenoci_ns.eval.diagnose import diagnose
    from plenoci_ns.eval.metrics import evaluate_scene
    from plenoci_ns.plenoptic import default_config
    from plenoci_ns.plenoptic.plenoci import canny_edges
    from plenoci_ns.render import render
    from plenoci_ns.scripts.eval import EvalConfig, main as eval_main

    root, runs, cfg, _ = calibrated
    diff = cfg.work / "diffs" / "box_plenoci"
    gt = root / "pair" / "after" / "change"
    t0 = time.time()
    eval_main(EvalConfig(pred=[diff], gt=[gt], diagnose=True))  # the CLI path: <pred>/diagnosis
    print(f"\ndiagnose: {time.time() - t0:.1f} s")
    out = diff / "diagnosis"
    r = json.loads((out / "diagnosis.json").read_text())
    assert (out / "diagnosis.md").is_file() and len(list((out / "views").glob("*.png"))) == 4
    assert len(list((out / "sample_views").glob("*.png"))) == 4
    with pytest.raises(Exception, match="exists"):
        diagnose(diff, gt, out)
    ev = evaluate_scene(diff, gt)
    by_stem = {row["stem"]: row for row in ev["images"]}
    m1 = load_model(_run_ref(runs["after"], "after"))
    m0 = load_model(_run_ref(runs["before"], "before"))
    cams = eval_and_sample_cameras(m1, 1).eval_cams
    ecfg = EvidenceConfig()
    for v in r["views"]:
        e = by_stem[v["stem"]]
        assert (v["hit_px"], v["miss_px"], v["false_alarm_px"]) == (e["tp"], e["fn"], e["fp"])
        assert v["hit_px"] + v["miss_px"] == v["gt_changed_px"]
        assert sum(v["miss_causes"].values()) == v["miss_px"]
        assert sum(x["px"] for x in v["false_alarms_by_instance"]) + v["false_alarm_px_unattributed"] == \
            v["false_alarm_px"]
        assert v["rerendered_mask_disagreement_px"] <= 0.01 * v["scored_px"]
        # edge rays straight from the renders: Canny of each model, displaced towards the foreground, as a set
        rays = set()
        for m in (m0, m1):
            q = render(m.gaussians, cams[v["stem"]])
            yx = torch.nonzero(canny_edges(q["rgb"], default_config().canny_low, default_config().canny_high))
            rays |= {tuple(p) for p in displace_towards_foreground(yx, q["depth"][..., 0], q["alpha"][..., 0],
                                                                    ecfg.displacement_px, ecfg.min_depth_grad).tolist()}
        g = cv2.imread(str(gt / f"{v['stem']}.png"), cv2.IMREAD_UNCHANGED)
        direct = sum(1 for y, x in rays if g[y, x] in (1, 2))
        assert v["edge_rays"] == len(rays) and v["gt_changed_px_on_edge_rays"] == direct
    t = r["totals"]
    assert t["hit_px"] + t["miss_px"] == t["gt_changed_px"] > 0
    # the moved box (GT instance map id 2 = box 1 + 1) is reached by edge rays and dominated by one instance
    moved = {o["object"]: o for o in r["objects"]}[2]
    assert moved["gt_changed_px"] > 0 and moved["edge_rays"] > 0 and moved["dominant_instance"] is not None
    assert r["instance_verdicts"] and all(x["failed_gates"] == [] for x in r["instances"] if x["changed"])
    print("diagnosis:", {k: r[k] for k in ("totals", "miss_causes", "edge_ray_coverage_of_gt", "instance_verdicts")})
