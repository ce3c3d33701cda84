"""The instance score's two switchable forms (ours, ``gating.gate_model``; module docstring of gating.py):
``s_m = (sum dbar + k mu_t) / (|A^m| + k) - r mu_t`` with mu_t the median anchor change of the model.
k = r = 0 is the paper's plain mean over anchors."""

import dataclasses

import torch

from plenoci_ns.change.evidence import ModelEvidence
from plenoci_ns.change.gating import Thresholds, gate_model, typical_anchor_change

PAPER = Thresholds(tau_inst=0.25, tau_anc=0.02, score_prior=0.0, score_relative=0.0, tau_vac=1.01)


def _scene(level: float, object_extra: float = 0.2, n_per=20, n_inst=6):
    """n_inst instances of n_per Gaussians, every Gaussian an anchor with dbar = level, instance 2's raised by
    ``object_extra``: a scene-wide nuisance ``level`` (exposure, relighting) and one changed object."""
    n = n_per * n_inst
    ids = torch.arange(n) // n_per
    ev = ModelEvidence.zeros(n)
    ev.count[:] = 4.0
    dbar = torch.full((n,), level, dtype=torch.float64)
    dbar[ids == 2] += object_extra
    ev.delta_sum[:] = 4.0 * dbar
    return ev, ids


def _scores(ev, ids, th):
    _, _, dec = gate_model(ev, ids, torch.ones(ids.shape[0]), th, 0)
    return {d.instance: d for d in dec}


def test_paper_form_is_the_plain_mean_over_anchors():
    ev, ids = _scene(0.05)
    ev.count[ids == 4] = 0.0  # no anchors there: no decision
    ev.delta_sum[ids == 4] = 0.0
    d = _scores(ev, ids, PAPER)
    assert 4 not in d
    assert abs(d[2].score - 0.25) < 1e-12 and abs(d[0].score - 0.05) < 1e-12
    assert d[2].changed and not d[0].changed


def test_relative_score_does_not_move_with_a_scene_wide_nuisance():
    rel = dataclasses.replace(PAPER, tau_inst=0.1, score_relative=1.0)
    for level in (0.02, 0.05, 0.09):
        ev, ids = _scene(level)
        mu = typical_anchor_change(ev.delta_sum / ev.count)
        assert abs(mu - level) < 1e-12  # five of six instances sit at the nuisance level
        d = _scores(ev, ids, rel)
        assert abs(d[2].score - 0.2) < 1e-12 and all(abs(d[m].score) < 1e-12 for m in d if m != 2)
        assert [m for m in d if d[m].changed] == [2]
    # the absolute score's decision flips with the nuisance alone: 0.22 < 0.25 <= 0.29
    assert not _scores(*_scene(0.02), PAPER)[2].changed
    assert _scores(*_scene(0.09), PAPER)[2].changed


def test_prior_ranks_a_well_covered_object_above_a_fragment_of_few_noisy_anchors():
    n = 200
    ids = torch.zeros(n, dtype=torch.long)
    ids[100:140] = 1  # an object: 40 anchors of dbar 0.30
    ids[140:150] = 2  # a fragment: 10 Gaussians, 2 anchors of dbar 0.60
    ev = ModelEvidence.zeros(n)
    ev.count[:140] = 2.0
    ev.delta_sum[:100] = 2.0 * 0.05
    ev.delta_sum[100:140] = 2.0 * 0.30
    ev.count[140:142] = 2.0
    ev.delta_sum[140:142] = 2.0 * 0.60
    plain = _scores(ev, ids, PAPER)
    assert plain[2].score > plain[1].score
    k = 5.0
    shrunk = _scores(ev, ids, dataclasses.replace(PAPER, score_prior=k))
    assert abs(shrunk[2].score - (1.2 + k * 0.05) / (2 + k)) < 1e-12
    assert abs(shrunk[1].score - (12.0 + k * 0.05) / (40 + k)) < 1e-12
    assert shrunk[1].score > shrunk[2].score
