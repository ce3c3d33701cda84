"""The shading test (ours, ``Thresholds.tau_shade``, ``gating.shading_ratio``): a changed instance whose colour change
one brightness factor explains (a shadow moved over a patch of floor) is not a change of the scene; a repaint (new
chromaticity), a retexture (a new pattern) and a vacant instance (a moved object) stay changed."""

import dataclasses

import numpy as np
import pytest
import torch

from colour_gate_scenes import floor_pair as _scene, gate_patch as _gate, report_stub, unmarked_decision
from plenoci_ns.change.gating import Thresholds, shading_ratio


TH = Thresholds(tau_inst=0.25, tau_anc=0.02, tau_phi=0.0, score_prior=0.0, score_relative=0.0, tau_vac=0.3,
                vacancy_radius=1.0, tau_shade=0.5)


def test_a_shadow_is_explained_by_one_gain_and_is_not_a_change():
    gap1, shade, ids1, patch = _scene(lambda p, rng: 0.45 * p)  # the patch now lies in a shadow
    d = _gate(gap1, shade, ids1, patch, TH)
    assert d.shading < 0.1 and not d.changed and d.vacancy < TH.tau_vac
    assert "shading < tau_shade" in d.failed_gates(TH)
    off = _gate(gap1, shade, ids1, patch, dataclasses.replace(TH, tau_shade=0.0))  # the paper's rule: changed
    assert off.changed and off.failed_gates(TH) == ["shading < tau_shade"]


@pytest.mark.parametrize("name,new", [
    ("repaint", lambda p, rng: np.broadcast_to(np.array([0.8, 0.2, 0.1]), p.shape).copy()),
    ("retexture", lambda p, rng: rng.uniform(0.2, 0.8, size=p.shape)),
])
def test_a_repaint_or_a_retexture_is_not_explained_by_one_gain(name, new):
    gap1, shade, ids1, patch = _scene(new)
    d = _gate(gap1, shade, ids1, patch, TH)
    assert d.shading > 0.6 and d.changed, name


def test_a_vacant_instance_is_exempt():
    gap1, shade, ids1, patch = _scene(lambda p, rng: 0.45 * p)
    gap1 = np.where(patch, 10.0, gap1)  # nothing of the other model near the patch: a moved or added object
    d = _gate(gap1, shade, ids1, patch, TH)
    assert d.shading < 0.1 and d.changed and d.vacancy == 1.0 and d.geometric


def test_shading_ratio_values():
    idv = torch.tensor([0, 0, 1, 1])
    counted = torch.tensor([True, True, True, False])
    p = np.array([[0.2, 0.4, 0.6], [0.5, 0.5, 0.5], [0.3, 0.3, 0.3], [0.9, 0.9, 0.9]])
    c = p.copy()
    c[:2] *= 0.5  # instance 0: one gain, q = 0
    c[2] = [0.6, 0.1, 0.2]  # instance 1: one Gaussian counted, g = 0.3 / 0.27; q by hand
    q = shading_ratio(c, p, idv, counted, 3).numpy()
    g = (c[2] @ p[2]) / (p[2] @ p[2])
    assert q[0] == pytest.approx(0.0, abs=1e-12)
    assert q[1] == pytest.approx(np.abs(c[2] - g * p[2]).sum() / np.abs(c[2] - p[2]).sum(), rel=1e-12)
    assert q[2] == 1.0  # no Gaussians
    # a Gaussian without a partner (NaN) is left out
    p2 = p.copy()
    p2[1] = np.nan
    assert shading_ratio(c, p2, idv, counted, 3).numpy()[0] == pytest.approx(0.0, abs=1e-12)


def test_the_report_lists_the_instances_the_shading_test_unmarked():
    """ns-plenoci-diff's report.json ``light_changes`` and report.md's section name each instance that only the
    shading test kept from being marked, with where it is; an instance that failed another gate is not listed."""
    from types import SimpleNamespace

    from plenoci_ns.change.run import _report_md, light_changes

    def dec(instance, score, shading):
        return unmarked_decision(1, instance, score, shading)

    means = torch.zeros(8, 3)
    means[4:] = torch.tensor([1.0, 2.0, 0.0])
    g = SimpleNamespace(means=means)
    ids = torch.tensor([0, 0, 0, 0, 1, 1, 1, 1])
    comp = SimpleNamespace(thresholds=TH, g0=g, g1=g, res=SimpleNamespace(
        decisions=[dec(0, 0.5, 0.9), dec(1, 0.5, 0.2), dec(2, 0.01, 0.2)], gating_ids=(ids, ids)))
    frame = {"world_frame": "data"}  # identity: model frame = world frame
    light = light_changes(comp, frame)
    assert [x["instance"] for x in light] == [1]  # 0 is kept as a change, 2 fails tau_inst as well
    assert light[0]["model"] == "after" and light[0]["box"]["center"] == pytest.approx([1.0, 2.0, 0.0])
    r = report_stub(TH, light_changes=light)
    md = _report_md(r, [])
    assert "## Not marked: changes of light (1)" in md and "| after | 1 | 4 | 0.500 | 0.20 | 0.00 |" in md
