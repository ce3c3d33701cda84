"""The change-detection core (paper sec. 4) on in-memory synthetic models with known instances.

The two models are independent samplings of the scene (different Gaussian counts and jitter), as two 3DGS
optimisations would be: box A moves (geometric), box B changes colour (appearance), the plane stays.
"""

from __future__ import annotations

import dataclasses

import pytest
import torch

import scenes as S
from plenoci_ns.change.detect import diff_models, farthest_point_sampling, load_threshold_preset
from plenoci_ns.change.features import FeatureConfig, FeatureExtractor
from plenoci_ns.plenoptic import default_config
from plenoci_ns.render import render


def _models(change: bool):
    g0 = S.change_scene(n_plane=60, jitter=0.0, seed=0)
    if change:
        g1 = S.change_scene(box_a=(-0.3, -0.6, 0.2), color_b=(0.15, 0.25, 0.85), n_plane=64, jitter=0.15, seed=1)
    else:
        g1 = S.change_scene(n_plane=64, jitter=0.15, seed=1)
    return g0, g1


def _gt(g0, g1, cam):
    """Ground truth at a view: union of both models' silhouettes of A (geometric) and B (appearance)."""
    lab = []
    for g in (g0, g1):
        ids = g.instance_ids
        ch = torch.stack([(ids == 1).float(), (ids == 2).float()], -1)
        lab.append(render(g, cam, features=ch, backend="torch")["features"])
    soft = torch.maximum(lab[0], lab[1])
    geo, app = soft[..., 0] >= 0.5, soft[..., 1] >= 0.5
    return geo | app, geo, app


@pytest.fixture(scope="module")
def extractor():
    return FeatureExtractor(FeatureConfig(backend="fallback"))


def _cfgs():
    return dataclasses.replace(default_config(), backend="torch")


def test_fps_spreads_views():
    pts = torch.tensor([[0.0, 0, 0], [0.1, 0, 0], [5, 0, 0], [5.1, 0, 0], [0, 5, 0]])
    assert farthest_point_sampling(pts, 3) == [0, 3, 4]


def test_moved_box_is_geometric_recoloured_box_is_appearance(extractor):
    torch.set_num_threads(1)
    g0, g1 = _models(change=True)
    sample = S.ring_cameras(8, radius=2.2, height=1.6, phase=0.2)
    evalc = {f"v{k}": c for k, c in enumerate(S.ring_cameras(4, radius=2.4, height=1.5, phase=0.9))}
    res = diff_models(g0, g1, sample, evalc, extractor, plenoci_cfg=_cfgs(), backend="torch",
                      train_cams=(sample, sample))  # both "captures" seen from the ring
    dec = {(d.model, d.instance): d for d in res.decisions}
    for t in (0, 1):
        assert dec[(t, 1)].changed and dec[(t, 1)].geometric, dec[(t, 1)]
        assert dec[(t, 2)].changed and not dec[(t, 2)].geometric, dec[(t, 2)]
        assert not dec[(t, 0)].changed, dec[(t, 0)]
    ious = []
    for name, cam in evalc.items():
        gt, gt_geo, gt_app = _gt(g0, g1, cam)
        m = res.masks[name]
        inter = (m["binary"] & gt).sum()
        union = (m["binary"] | gt).sum()
        ious.append(float(inter) / max(1, int(union)))
        if gt_geo.sum() > 20:
            assert float((m["classes"][gt_geo & m["binary"]] == 1).float().mean()) > 0.8
        if gt_app.sum() > 20:
            assert float((m["classes"][gt_app & m["binary"]] == 2).float().mean()) > 0.8
    assert sum(ious) / len(ious) >= 0.6, ious


def test_independent_models_of_unchanged_scene_report_nothing(extractor):
    torch.set_num_threads(1)
    g0, g1 = _models(change=False)
    sample = S.ring_cameras(8, radius=2.2, height=1.6, phase=0.2)
    evalc = {f"v{k}": c for k, c in enumerate(S.ring_cameras(3, radius=2.4, height=1.5, phase=0.9))}
    res = diff_models(g0, g1, sample, evalc, extractor, plenoci_cfg=_cfgs(), backend="torch",
                      train_cams=(sample, sample))
    assert not any(d.changed for d in res.decisions), [d for d in res.decisions if d.changed]
    fp = sum(int(m["binary"].sum()) for m in res.masks.values())
    assert fp == 0


def test_preset_loads():
    # the global preset's values are fitted (configs/change.yaml provenance): the loader gives Thresholds(), whose
    # defaults are the file's (checked in the next test); tau_mask stays the paper's 0.5
    from plenoci_ns.change.gating import Thresholds

    th = load_threshold_preset()
    assert th == Thresholds() and th.tau_mask == 0.5


def test_thresholds_are_read_from_the_one_preset(tmp_path):
    # Thresholds() takes its defaults from configs/change.yaml at import (no second copy to keep in sync); a preset
    # file that omits keys falls back to those, unknown keys are refused
    import yaml

    from plenoci_ns.change.gating import PRESET_PATH, Thresholds

    data = yaml.safe_load(PRESET_PATH.read_text())
    assert Thresholds().to_dict() == {k: float(v) for k, v in data["thresholds"].items()}
    assert "provenance" in data and data["provenance"]["date"]
    p = tmp_path / "p.yaml"
    p.write_text("thresholds:\n  tau_inst: 0.77\n")
    th = load_threshold_preset(p)
    assert th.tau_inst == 0.77 and th.tau_anc == Thresholds().tau_anc
    p.write_text("thresholds:\n  tau_nope: 1\n")
    with pytest.raises(ValueError, match="unknown threshold keys"):
        load_threshold_preset(p)


def test_an_older_reports_thresholds_read_with_the_later_switches_off():
    """A diff report written before tau_snr / tau_phi existed ran without them: reading its thresholds must not turn
    today's preset values of those gates on (ns-plenoci-eval --diagnose re-gates with what the diff ran with)."""
    from plenoci_ns.change.gating import SWITCHES_OFF, Thresholds, thresholds_of_report

    old = {k: v for k, v in Thresholds().to_dict().items()
           if k not in ("tau_snr", "tau_phi", "phi_sigmas", "phi_level", "tau_shade", "tau_colour", "trim_colour")}
    th = thresholds_of_report(old)
    assert th.tau_phi == SWITCHES_OFF["tau_phi"] == 0.0 and th.tau_snr == 0.0
    assert Thresholds().tau_shade > 0 and th.tau_shade == SWITCHES_OFF["tau_shade"] == 0.0
    assert Thresholds().tau_colour > 0 and th.tau_colour == SWITCHES_OFF["tau_colour"] == 0.0
    assert Thresholds().trim_colour > 0 and th.trim_colour == SWITCHES_OFF["trim_colour"] == 0.0
    assert th.tau_inst == old["tau_inst"]
    # a report that records the switches keeps them
    assert thresholds_of_report({**old, "tau_phi": 0.7}).tau_phi == 0.7


def test_dense_preset_changes_only_anchor_fraction_ref():
    """configs/change_dense.yaml (for models much denser than the benchmark's) is read by ns-plenoci-diff's strict
    reader and differs from the global preset in anchor_fraction_ref alone."""
    from plenoci_ns.change.gating import Thresholds
    from plenoci_ns.change.run import read_thresholds
    from plenoci_ns.resources import data_dir

    dense, _ = read_thresholds(data_dir("configs") / "change_dense.yaml")
    glob = dataclasses.asdict(Thresholds())
    diff = {k: v for k, v in dataclasses.asdict(dense).items() if v != glob[k]}
    assert diff == {"anchor_fraction_ref": 0.25}


def test_second_tier_passes_a_coherent_instance_under_tau_inst_and_nothing_else():
    """tau_inst_low (gating.py, the second tier): an instance scoring under tau_inst is changed when its score
    reaches tau_inst_low and nearly every anchor changed (phi >= tau_phi_high); one scoring the same from a minority
    of strongly changed anchors is not; off (0) is the one-tier gate."""
    from plenoci_ns.change.evidence import ModelEvidence
    from plenoci_ns.change.gating import Thresholds, gate_model

    # instance 0: 20 anchors, each changed by 0.09 (score 0.09 - mu, phi 1); instance 1: 20 anchors, 4 changed by
    # 0.45 and 16 at the scene's level (score ~0.09 - mu, phi 0.2); instance 2: a background of 400 anchors at the
    # scene's level (mu ~ 0.005), instance 3: 20 anchors changed by 0.2 (phi 1; the first tier passes it)
    sizes = (20, 20, 400, 20)
    ids = torch.cat([torch.full((n,), i, dtype=torch.long) for i, n in enumerate(sizes)])
    N = ids.shape[0]
    ev = ModelEvidence.zeros(N)
    ev.count[:] = 1.0
    d = torch.full((N,), 0.005, dtype=torch.float64) + 0.001 * torch.rand(N, generator=torch.Generator().manual_seed(0),
                                                                           dtype=torch.float64)
    d[:20] = 0.095
    d[20:24] = 0.455
    d[440:] = 0.2
    ev.delta_sum[:] = d
    opacity = torch.full((N,), 0.9)
    base = Thresholds(tau_inst=0.1, tau_anc=0.2, tau_phi=0.7, phi_sigmas=3.0, phi_level=0.1, tau_snr=0.0,
                      score_prior=0.0, score_relative=1.0, tau_inst_low=0.0, tau_phi_high=0.95)
    per = lambda ch: [bool(ch[ids == i].all()) for i in range(4)]  # noqa: E731
    off, _, d_off = gate_model(ev, ids, opacity, base, 0)
    assert per(off) == [False, False, False, True]
    assert next(x for x in d_off if x.instance == 0).failed_gates(base) == ["score < tau_inst"]
    on_th = dataclasses.replace(base, tau_inst_low=0.07)
    on, _, d_on = gate_model(ev, ids, opacity, on_th, 0)
    assert per(on) == [True, False, False, True]
    dec = {x.instance: x for x in d_on}
    assert dec[0].failed_gates(on_th) == [] and dec[0].phi == 1.0
    assert dec[1].phi == pytest.approx(0.2) and set(dec[1].failed_gates(on_th)) == {"score < tau_inst", "phi < tau_phi"}
    # phi_high is what keeps instance 1 out: at 0.2 it passes too; a tau_inst_low above instance 0's score keeps it out
    loose, _, _ = gate_model(ev, ids, opacity, dataclasses.replace(on_th, tau_phi_high=0.2), 0)
    assert per(loose) == [True, True, False, True]
    strict, _, _ = gate_model(ev, ids, opacity, dataclasses.replace(on_th, tau_inst_low=0.095), 0)
    assert per(strict) == [False, False, False, True]


def test_anchor_fraction_ref_scales_the_occupancy_gate_on_models_sparser_in_anchors():
    """anchor_fraction_ref (gating.occupancy_scale): a model with fewer anchors per primitive than f_ref gets
    tau_anc f_t / f_ref; at or above f_ref, or with the switch off, the gate is tau_anc."""
    from plenoci_ns.change.evidence import ModelEvidence
    from plenoci_ns.change.gating import Thresholds, gate_model, model_occupancy, occupancy_scale

    assert occupancy_scale(10, 100, 0.0) == 1.0 and occupancy_scale(30, 100, 0.2) == 1.0
    assert abs(occupancy_scale(10, 100, 0.2) - 0.5) < 1e-12 and occupancy_scale(5, 0, 0.2) == 1.0
    # instance 0: 100 primitives, 18 of them anchors that changed (psi 0.18 < tau_anc 0.2); instance 1: a large
    # unchanged background of 900 primitives, 72 anchors at the scene's level. f_t = 90 / 1000 = 0.09.
    N = 1000
    ids = torch.cat([torch.zeros(100, dtype=torch.long), torch.ones(900, dtype=torch.long)])
    ev = ModelEvidence.zeros(N)
    a0, a1 = torch.arange(18), 100 + torch.arange(72)
    ev.count[a0], ev.delta_sum[a0] = 1.0, 0.6
    ev.count[a1], ev.delta_sum[a1] = 1.0, 0.02 + 0.001 * torch.arange(72, dtype=torch.float64) / 72
    opacity = torch.full((N,), 0.9)
    base = Thresholds(tau_inst=0.1, tau_anc=0.2, tau_phi=0.0, tau_snr=0.0, score_prior=0.0)
    off, _, d_off = gate_model(ev, ids, opacity, base, 0)
    assert not bool(off[:100].any())  # psi 0.18 < 0.2
    assert "psi < tau_anc" in next(d for d in d_off if d.instance == 0).failed_gates(base)
    on_th = dataclasses.replace(base, anchor_fraction_ref=0.1)  # scale 0.9: the gate is 0.18
    on, _, d_on = gate_model(ev, ids, opacity, on_th, 0)
    assert bool(on[:100].all()) and not bool(on[100:].any())
    d0 = next(d for d in d_on if d.instance == 0)
    assert abs(d0.occupancy - 0.9) < 1e-12 and d0.failed_gates(on_th) == []
    # a reference at or below the model's own anchor fraction changes nothing
    same, _, _ = gate_model(ev, ids, opacity, dataclasses.replace(base, anchor_fraction_ref=0.09), 0)
    assert torch.equal(same, off)
    # model_occupancy (report.json occupancy_gates) states the gates gate_model applied; Gaussians without an id
    # or under min_opacity are not counted
    occ = model_occupancy(ev, ids, opacity, on_th)
    assert occ["counted_primitives"] == 1000 and occ["anchors"] == 90 and abs(occ["anchor_fraction"] - 0.09) < 1e-12
    assert abs(occ["gate_scale"] - 0.9) < 1e-12 and abs(occ["tau_anc"] - 0.18) < 1e-12
    assert abs(occ["tau_anc_geo"] - on_th.tau_anc_geo * 0.9) < 1e-12
    ids2, op2 = ids.clone(), opacity.clone()
    ids2[:10], op2[10:20] = -1, 0.01  # ten anchors without an id; ten under min_opacity, eight of them anchors
    occ2 = model_occupancy(ev, ids2, op2, base)
    assert occ2["counted_primitives"] == 980 and occ2["anchors"] == 72 and occ2["gate_scale"] == 1.0
    assert occ2["tau_anc"] == base.tau_anc
    # f_t 0.09 / 0.073 are under the sparsest fit model's 0.159: flagged; a model at the fit data's median is not
    assert occ["below_fit_range"] and occ2["below_fit_range"]
    ev3 = ModelEvidence.zeros(N)
    ev3.count[:311] = 1.0
    assert not model_occupancy(ev3, ids, opacity, base)["below_fit_range"]
