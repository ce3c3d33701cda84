"""The vacancy test of the geometric gate (ours, ``gating.counterpart_gap`` / ``gate_model``): a changed instance is
geometric when the other model has no surface where its Gaussians are; a repaint, seen on the same surface by both
models, is not."""

import numpy as np
import torch

from plenoci_ns.change.evidence import ModelEvidence
from plenoci_ns.change.gating import Thresholds, counterpart_gap, gate_model


def _plane(rng, n_side=20, jitter=0.01):
    u, v = np.meshgrid(np.linspace(0, 1, n_side), np.linspace(0, 1, n_side))
    p = np.stack([u.ravel(), v.ravel(), np.zeros(u.size)], -1)
    return p + rng.normal(scale=jitter, size=p.shape)


SIGMA = 0.03
"""Every Gaussian's largest standard deviation: about half the points' spacing (0.053 on the floor), as splats."""


def _gap(m0, m1, op0=None, op1=None, scale=1.0):
    op0 = np.ones(len(m0)) if op0 is None else op0
    op1 = np.ones(len(m1)) if op1 is None else op1
    return counterpart_gap([scale * m0, scale * m1], [np.full(len(m0), scale * SIGMA), np.full(len(m1), scale * SIGMA)],
                           [op0, op1], 0.05)


def _pair(seed=0):
    """before: a floor; after: the same floor (independently jittered) and a small cube of points above it."""
    rng = np.random.default_rng(seed)
    floor0, floor1 = _plane(rng), _plane(rng)
    c = np.stack(np.meshgrid(*[np.linspace(0.4, 0.6, 4)] * 3), -1).reshape(-1, 3) + np.array([0, 0, 0.3])
    m0, m1 = floor0, np.concatenate([floor1, c])
    ids1 = np.concatenate([np.zeros(len(floor1), dtype=np.int64), np.ones(len(c), dtype=np.int64)])
    return m0, m1, ids1, len(floor1)


def test_an_added_object_is_vacant_and_the_shared_floor_is_not():
    m0, m1, ids1, nf = _pair()
    gap0, gap1 = _gap(m0, m1)
    assert np.median(gap1[:nf]) < 1.5 and np.median(gap0) < 1.5  # independent jitter: the same surface
    assert (gap1[nf:] > 2.0).all()  # the cube floats 0.3 above a floor of spacing ~0.05
    # the ratio does not depend on the frame's scale (means and sigmas scaled together)
    s0, s1 = _gap(m0, m1, scale=3.0)
    np.testing.assert_allclose(s1, gap1, rtol=1e-9)


def test_transparent_gaussians_of_the_other_model_are_not_surface():
    m0, m1, ids1, nf = _pair()
    # before also has points where the cube is, but all below min_opacity: the cube is still vacant
    m0b = np.concatenate([m0, m1[nf:]])
    op0 = np.concatenate([np.ones(len(m0)), np.full(len(m1) - nf, 0.01)])
    _, gap1 = _gap(m0b, m1, op0)
    assert (gap1[nf:] > 2.0).all()
    op0[len(m0):] = 1.0  # now opaque: the cube has a counterpart
    _, gap1 = _gap(m0b, m1, op0)
    assert (gap1[nf:] < 1e-9).all()


def _evidence(n, changed_rows, wgeo=0.0):
    ev = ModelEvidence.zeros(n)
    ev.count[changed_rows] = 2.0
    ev.delta_sum[changed_rows] = 1.0  # dbar 0.5 >= tau_inst
    ev.plenoci_count[changed_rows] = 1.0
    ev.wgeo_sum[changed_rows] = wgeo
    ev.wgeo_delta_sum[changed_rows] = 0.5 * wgeo
    return ev


def test_vacancy_makes_a_changed_instance_geometric_and_tau_vac_above_one_is_the_papers_rule():
    m0, m1, ids1, nf = _pair()
    gap = _gap(m0, m1)[1]
    n = len(m1)
    ev = _evidence(n, torch.arange(nf, n))  # the cube changed; no PlenoCI evidence (w_geo = 0)
    ids = torch.as_tensor(ids1)
    op = torch.ones(n)
    # the paper's absolute score (score_prior = score_relative = 0): every anchor here is the changed cube's, so the
    # relative form's reference level would be the change itself (gating.py module docstring)
    th = Thresholds(tau_inst=0.25, tau_anc=0.02, tau_vac=0.2, vacancy_radius=2.0, score_prior=0.0, score_relative=0.0)
    changed, geometric, dec = gate_model(ev, ids, op, th, 1, gap=gap)
    cube = next(d for d in dec if d.instance == 1)
    assert cube.changed and cube.geometric and cube.vacancy == 1.0
    assert cube.failed_geo_gates(th) == []
    assert bool(geometric[nf:].all()) and not bool(geometric[:nf].any())
    paper = Thresholds(tau_inst=0.25, tau_anc=0.02, tau_vac=1.01, vacancy_radius=2.0, score_prior=0.0,
                       score_relative=0.0)
    _, geometric_p, dec_p = gate_model(ev, ids, op, paper, 1, gap=gap)
    cube_p = next(d for d in dec_p if d.instance == 1)
    assert cube_p.changed and not cube_p.geometric and "vacancy < tau_vac" in cube_p.failed_geo_gates(paper)
    assert not bool(geometric_p.any())
    # without gap the PlenoCI gates alone decide (vacancy 0)
    _, g_none, _ = gate_model(ev, ids, op, th, 1)
    assert not bool(g_none.any())


def test_a_repainted_floor_stays_appearance():
    m0, m1, ids1, nf = _pair(seed=1)
    gap = _gap(m0, m1)[1]
    n = len(m1)
    ev = _evidence(n, torch.arange(0, nf))  # the floor changed colour; the cube did not
    # absolute score, as above
    th = Thresholds(tau_inst=0.25, tau_vac=0.2, vacancy_radius=2.0, score_prior=0.0, score_relative=0.0)
    changed, geometric, dec = gate_model(ev, torch.as_tensor(ids1), torch.ones(n), th, 1, gap=gap)
    floor = next(d for d in dec if d.instance == 0)
    assert floor.changed and not floor.geometric and floor.vacancy < 0.05
    # the preset's vacancy test (tau_vac, vacancy_radius fitted on calib): at its tighter radius more of the two
    # models' jittered floor counts as vacant, but the floor stays below tau_vac
    preset = Thresholds(tau_inst=0.25, score_prior=0.0, score_relative=0.0)
    _, _, dec_p = gate_model(ev, torch.as_tensor(ids1), torch.ones(n), preset, 1, gap=gap)
    floor_p = next(d for d in dec_p if d.instance == 0)
    assert floor_p.changed and not floor_p.geometric and floor_p.vacancy < preset.tau_vac


def test_gap_is_in_units_of_each_gaussians_own_extent_not_of_a_packed_models_spacing():
    """MCMC clones packed at almost one point make a model's neighbour spacing tiny; the gap must not see the other
    model's surface as absent then (the 160x120 demo models: every instance came out vacant with that unit)."""
    m0, m1, ids1, nf = _pair()
    rng = np.random.default_rng(3)
    m0c = np.repeat(m0, 5, axis=0) + rng.normal(scale=1e-4, size=(5 * len(m0), 3))  # 5 clones per before point
    gap0, gap1 = _gap(m0c, m1)
    assert np.median(gap1[:nf]) < 1.0 and np.median(gap0) < 1.0  # the floor has its counterpart in both models
    assert (gap1[nf:] > 2.0).all()  # the cube still has none
    # a Gaussian twice as large reaches twice as far
    s1 = counterpart_gap([m0c, m1], [np.full(len(m0c), SIGMA), np.full(len(m1), 2 * SIGMA)],
                         [np.ones(len(m0c)), np.ones(len(m1))], 0.05)[1]
    np.testing.assert_allclose(s1, gap1 / 2, rtol=1e-12)


def _same_place_decisions(wgeo_before, wgeo_after, vacancy):
    """One box seen in the same place by both models, its before side gated geometric, its after side appearance."""
    from plenoci_ns.change.gating import InstanceDecision

    def dec(model, geometric, wgeo):
        return InstanceDecision(model=model, instance=1, n_primitives=64, n_anchors=40, score=0.3, psi=0.6,
                                changed=True, geo_score=0.4, geo_psi=0.3, geo_mass=wgeo * 100, mean_wgeo=wgeo,
                                n_plenoci_rays=100, geometric=geometric, vacancy=vacancy)

    return [dec(0, True, wgeo_before), dec(1, False, wgeo_after)]


def test_a_same_place_change_whose_sides_disagree_is_classified_by_its_vacancy():
    """As the box pair's repaint after a renderer change (before side mean w_geo 0.55, geometric; after side 0.38;
    vacancy 0 on both): here 0.65 / 0.45, pooled 0.55 >= tau_wgeo, which made it geometric under the old rule. The
    vacancy decides now, both ways."""
    from plenoci_ns.change.changes import ModelGeometry, group_changes

    rng = np.random.default_rng(0)
    box = rng.uniform(0.4, 0.6, size=(64, 3))
    floor = _plane(rng)
    world = (np.concatenate([floor, box]), np.concatenate([floor, box + 1e-3]))
    ids = tuple(np.concatenate([np.zeros(len(floor), dtype=np.int64), np.ones(64, dtype=np.int64)]) for _ in range(2))
    geom = ModelGeometry(world, (np.full((len(world[0]), 3), 0.5),) * 2, ids)
    for vac, want in ((0.0, "appearance"), (0.6, "geometric")):
        changes, _, _ = group_changes(_same_place_decisions(0.65, 0.45, vac), None, None, None, tau_wgeo=0.5,
                                      geometry=geom, tau_vac=0.2)
        assert [c["class"] for c in changes] == [want], (vac, changes)
    # without the vacancy test the pooled mean w_geo decides, as the paper's tau_wgeo gate would
    changes, _, _ = group_changes(_same_place_decisions(0.65, 0.45, 0.0), None, None, None, tau_wgeo=0.5,
                                  geometry=geom, tau_vac=None)
    assert [c["class"] for c in changes] == ["geometric"]
