"""benchmarks/diagnose_suite.py's summaries over many diagnoses (per-shape instance layer, false alarms by object,
near misses) on hand-made diagnosis dicts, and its --sets input checks."""

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import diagnose_suite as DS  # noqa: E402
from plenoci_ns.change.gating import Thresholds  # noqa: E402


def _obj(name, purity, recall, merged=False, scored=True):
    ok = scored and purity >= 0.8 and recall >= 0.8 and not merged
    return {"name": name, "purity": purity, "recall": recall, "merged_into_background": merged, "scored": scored,
            "ok": ok}


def _diag(before, after, fa=()):
    return {"gaussian_instance_quality": {"available": True, "before": {"objects": before},
                                          "after": {"objects": after}},
            "objects": [{"name": n, "false_alarm_px": px} for n, px in fa]}


def test_instance_layer_by_shape_counts_why_objects_fail():
    d1 = _diag([_obj("diffuse_rod_10", 0.7, 0.95), _obj("glossy_box_11", 0.9, 0.9)],
               [_obj("diffuse_textured_panel_12", 0.95, 0.5), _obj("metal_rod_13", 0.6, 0.4)])
    d2 = _diag([_obj("metal_flat_10", 0.5, 0.9, merged=True), _obj("specular_rod_11", 0.1, 0.1, scored=False)],
               [_obj("glossy_box_11", 0.99, 0.99)])
    no_maps = {"gaussian_instance_quality": {"available": False}, "objects": []}
    out = DS.instance_layer_by_shape([d1, d2, no_maps])
    assert out["models"] == 4 and out["models_all_ok"] == 1  # only d2's after model has every scored object ok
    assert out["shapes"]["rod"] == {"objects": 2, "not_ok": 2, "purity": 1, "purity+recall": 1}
    assert out["shapes"]["panel"] == {"objects": 1, "not_ok": 1, "recall": 1}
    assert out["shapes"]["flat"] == {"objects": 1, "not_ok": 1, "purity+merged": 1}
    assert out["shapes"]["box"] == {"objects": 2}


def test_false_alarms_are_summed_by_material():
    ds = [_diag([], [], fa=[("transparent_sphere_12", 700), ("ground", 50), ("metal_flat_10", 0)]),
          _diag([], [], fa=[("transparent_box_15 [geometric/move]", 300), ("ground", 25)])]
    assert DS.false_alarms_by_object(ds) == {"transparent": 1000, "ground": 75}


def _inst(score, phi=0.9, psi=0.4, colour=2.0, shading=1.0, vacancy=0.1, anchors=30, truth=False, px=100, gt_px=0):
    return {"tag": "t", "pair": "p", "model": "before", "instance": 1, "n_primitives": 100, "n_anchors": anchors,
            "score": score, "psi": psi, "phi": phi, "colour": colour, "shading": shading, "vacancy": vacancy,
            "changed": False, "geo_score": 0.0, "geo_psi": 0.0, "geo_mass": 0.0, "mean_wgeo": 0.0,
            "n_plenoci_rays": 0, "geometric": False,  # the rest of a diagnosis's instance row
            "eval_px": px, "eval_gt_changed_px": gt_px, "truth_changed": truth}


def test_near_misses_are_the_instances_just_under_tau_inst_that_every_other_gate_passes():
    th = Thresholds(tau_inst=0.1, tau_anc=0.2, tau_phi=0.7, tau_colour=1.2, tau_shade=0.6, tau_vac=0.3, tau_snr=0.0,
                    tau_inst_low=0.0, tau_mutual=0.0)
    rows = [
        _inst(0.09, anchors=150, truth=True, px=500, gt_px=480),  # in: a missed change with many anchors
        _inst(0.07, anchors=10, px=40),                           # in: unchanged, few anchors
        _inst(0.09, colour=1.0, vacancy=0.5, anchors=60, px=30),  # in: colour under 1.2 but vacant, so not unmarked
        _inst(0.12),                                              # out: already over tau_inst
        _inst(0.05),                                              # out: under the band
        _inst(0.09, phi=0.5),                                     # out: phi
        _inst(0.09, psi=0.1),                                     # out: psi
        _inst(0.09, colour=1.0),                                  # out: the colour test unmarks it
        _inst(0.09, shading=0.4),                                 # out: the shading test unmarks it
        _inst(0.09, anchors=0),                                   # out: no anchors
        dict(_inst(0.09), truth_changed=None),                    # out: no evaluation pixels
    ]
    out = DS.near_misses(rows, 0.06, th)
    assert len(out["instances"]) == 3
    bins = {b["anchors"]: b for b in out["bins"]}
    assert bins["0-19"] == {"anchors": "0-19", "changed": 0, "changed_gt_px": 0, "unchanged": 1, "unchanged_px": 40}
    assert bins["50-99"]["unchanged"] == 1 and bins["50-99"]["unchanged_px"] == 30
    assert bins[">= 100"]["changed"] == 1 and bins[">= 100"]["changed_gt_px"] == 480
    assert out["rule"]["near_score"] == 0.06


def test_sets_are_checked_before_anything_is_diagnosed(tmp_path):
    with pytest.raises(SystemExit, match="TAG=PAIRS=DIFFS"):
        DS.main(["--sets", "only_a_tag", "--report", str(tmp_path / "r")])
    pairs, diffs = tmp_path / "pairs", tmp_path / "diffs"
    (pairs / "calib_00_move").mkdir(parents=True)
    (pairs / "calib_00_move" / "pair.json").write_text(json.dumps({"changes": []}))
    diffs.mkdir()
    with pytest.raises(SystemExit, match="no pair of .* has a PlenoCI diff"):
        DS.main(["--sets", f"a={pairs}={diffs}", "--report", str(tmp_path / "r")])
    with pytest.raises(SystemExit, match="is not a folder"):
        DS.main(["--sets", f"a={pairs}={tmp_path / 'missing'}", "--report", str(tmp_path / "r")])
    with pytest.raises(SystemExit):  # argparse: one input mode at a time
        DS.main(["--sets", f"a={pairs}={diffs}", "--suite", str(pairs), "--report", str(tmp_path / "r")])
    assert not (tmp_path / "r").exists()
