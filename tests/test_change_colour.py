"""The colour test (ours, ``Thresholds.tau_colour``, ``gating.colour_ratio``): a changed instance whose Gaussians
differ from their partners in the other model no more than the pair's Gaussians typically do kept its colour and its
place -- the evidence that reached it came from something else -- and is not marked; a repaint, a retexture and a
vacant instance (a moved object) stay changed."""

import dataclasses

import numpy as np
import pytest
import torch

from colour_gate_scenes import floor_pair, gate_patch as _gate, report_stub, unmarked_decision
from plenoci_ns.change.gating import Thresholds, colour_ratio


def _scene(after_patch_rgb, seed=0):
    """Two models of one textured floor whose colours differ by 0.03 everywhere (independent optimisations); the
    after patch's new colours come from its own."""
    return floor_pair(after_patch_rgb, seed, noise=0.03, from_after=True)


TH = Thresholds(tau_inst=0.25, tau_anc=0.02, tau_phi=0.0, score_prior=0.0, score_relative=0.0, tau_vac=0.3,
                vacancy_radius=1.0, tau_shade=0.0, tau_colour=1.2)


def test_an_instance_that_kept_its_colours_is_not_a_change():
    gap1, shade, ids1, patch = _scene(lambda c, rng: c)  # the rays changed, the patch's colours did not
    d = _gate(gap1, shade, ids1, patch, TH)
    assert d.colour == pytest.approx(1.0, abs=0.25) and not d.changed and d.vacancy < TH.tau_vac
    assert d.failed_gates(TH) == ["colour < tau_colour"]
    off = _gate(gap1, shade, ids1, patch, dataclasses.replace(TH, tau_colour=0.0))  # the paper's rule: changed
    assert off.changed and off.colour == pytest.approx(d.colour)


@pytest.mark.parametrize("name,new", [
    ("repaint", lambda c, rng: np.broadcast_to(np.array([0.8, 0.2, 0.1]), c.shape).copy()),
    ("retexture", lambda c, rng: rng.uniform(0.2, 0.8, size=c.shape)),
])
def test_a_repaint_or_a_retexture_changes_the_colours(name, new):
    gap1, shade, ids1, patch = _scene(new)
    d = _gate(gap1, shade, ids1, patch, TH)
    assert d.colour > 2.0 and d.changed, name


def test_a_vacant_instance_is_exempt():
    gap1, shade, ids1, patch = _scene(lambda c, rng: c)
    gap1 = np.where(patch, 10.0, gap1)  # nothing of the other model near the patch: a moved or added object
    d = _gate(gap1, shade, ids1, patch, TH)
    assert d.changed and d.vacancy == 1.0 and d.geometric


def test_colour_ratio_values():
    idv = torch.tensor([0, 0, 1, 1, 2])
    counted = torch.tensor([True, True, True, False, True])
    p = np.zeros((5, 3))
    c = p.copy()
    c[0, 0], c[1, 1], c[2] = 0.3, 0.1, [0.1, 0.1, 0.1]  # |c - p|_1: 0.3, 0.1, 0.3, (not counted), 0
    r = colour_ratio(c, p, idv, counted, 4).numpy()
    mean = (0.3 + 0.1 + 0.3 + 0.0) / 4
    assert r[0] == pytest.approx(0.2 / mean) and r[1] == pytest.approx(0.3 / mean) and r[2] == 0.0
    assert np.isnan(r[3])  # no Gaussians
    p2 = p.copy()
    p2[0] = np.nan  # a Gaussian without a partner is left out of both means
    r2 = colour_ratio(c, p2, idv, counted, 4).numpy()
    assert r2[0] == pytest.approx(0.1 / ((0.1 + 0.3) / 3))
    assert np.isnan(colour_ratio(p, p, idv, counted, 4).numpy()).all()  # no difference anywhere: no test


def test_the_report_lists_the_instances_the_colour_test_unmarked():
    """report.json ``same_colour`` and report.md's section name each instance that only the colour test kept from
    being marked; one the shading test also unmarked is listed with the changes of light instead."""
    from types import SimpleNamespace

    from plenoci_ns.change.run import _report_md, light_changes, same_colour

    def dec(instance, shading, colour):
        return unmarked_decision(0, instance, 0.5, shading, colour)

    th = dataclasses.replace(TH, tau_shade=0.6)
    means = torch.zeros(12, 3)
    means[4:8] = torch.tensor([1.0, 2.0, 0.0])
    g = SimpleNamespace(means=means)
    ids = torch.tensor([0] * 4 + [1] * 4 + [2] * 4)
    comp = SimpleNamespace(thresholds=th, g0=g, g1=g, res=SimpleNamespace(
        decisions=[dec(0, 0.9, 3.0), dec(1, 0.9, 0.8), dec(2, 0.3, 0.8)], gating_ids=(ids, ids)))
    frame = {"world_frame": "data"}
    same, light = same_colour(comp, frame), light_changes(comp, frame)
    assert [x["instance"] for x in same] == [1] and [x["instance"] for x in light] == [2]
    assert same[0]["model"] == "before" and same[0]["box"]["center"] == pytest.approx([1.0, 2.0, 0.0])
    r = report_stub(th, light_changes=light, same_colour=same)
    md = _report_md(r, [])
    assert "## Not marked: colours unchanged (1)" in md and "| before | 1 | 4 | 0.500 | 0.80 | 0.00 |" in md
    assert "## Not marked: changes of light (1)" in md
