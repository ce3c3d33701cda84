"""The mutual test (ours, ``Thresholds.tau_mutual``, ``detect.mutual_test``): a weak change that is not vacant and that
the other model does not mark where it is -- an unchanged transparent object whose rays borrowed a change -- is
unmarked; a change both models mark, a strong one and a vacant one (an added object) stay. Off by default."""

import dataclasses

import numpy as np
import torch

from plenoci_ns.change.detect import mutual_test
from plenoci_ns.change.gating import InstanceDecision, Thresholds

TH = Thresholds(tau_vac=0.3, tau_mutual=0.05, mutual_score=0.15)


def _decision(model, score=0.12, vacancy=0.1):
    return InstanceDecision(model=model, instance=1, n_primitives=5, n_anchors=5, score=score, psi=1.0, changed=True,
                            geo_score=0.0, geo_psi=0.0, geo_mass=0.0, mean_wgeo=0.0, n_plenoci_rays=0,
                            geometric=vacancy >= 0.3, vacancy=vacancy, phi=1.0)


def _run(marked_after: bool, th=TH, **kw):
    """Two models of 10 Gaussians each; instance 1 is Gaussians 0-4 in both, partners are the same index. The
    before model's instance 1 is marked; the after model's too when ``marked_after``."""
    ids = [torch.tensor([1] * 5 + [0] * 5)] * 2
    opac = [torch.full((10,), 0.5)] * 2
    changed = [ids[0] == 1, (ids[1] == 1) & marked_after]
    geometric = [torch.zeros(10, dtype=torch.bool)] * 2
    partner = (np.arange(10), np.arange(10))
    dec = [_decision(0, **kw)] + ([_decision(1, **kw)] if marked_after else [])
    c, g = mutual_test(dec, changed, geometric, ids, opac, th, partner)
    return dec, c


def test_a_weak_change_only_one_model_marks_is_unmarked():
    dec, c = _run(marked_after=False)
    assert dec[0].mutual == 0.0 and not dec[0].changed and not bool(c[0].any())
    assert dec[0].failed_gates(TH)[-1] == "mutual < tau_mutual"


def test_a_change_both_models_mark_stays():
    dec, c = _run(marked_after=True)
    assert [d.mutual for d in dec] == [1.0, 1.0] and all(d.changed for d in dec)
    assert bool(c[0][:5].all()) and bool(c[1][:5].all())
    assert "mutual < tau_mutual" not in dec[0].failed_gates(TH)


def test_a_strong_or_a_vacant_change_stays_and_the_test_can_be_off():
    dec, c = _run(marked_after=False, score=0.3)  # at least mutual_score: a real change one model split differently
    assert dec[0].changed and bool(c[0][:5].all())
    dec, c = _run(marked_after=False, vacancy=0.8)  # the other model has no surface there: an added object
    assert dec[0].changed and bool(c[0][:5].all())
    off = dataclasses.replace(TH, tau_mutual=0.0)
    dec, c = _run(marked_after=False, th=off)
    assert dec[0].changed and not dec[0].unmarked_by_mutual(off)


def test_the_preset_has_it_off():
    assert Thresholds().tau_mutual == 0.0
