"""Shared scene and report stubs of the two colour-reading gates' tests (tests/test_change_shading.py,
tests/test_change_colour.py): a textured floor seen by two models whose after patch (instance 1) gets new colours,
gated with every anchor of the patch changed; and the report pieces their report tests fill in."""

import numpy as np
import torch

from plenoci_ns.change.evidence import ModelEvidence
from plenoci_ns.change.gating import InstanceDecision, counterpart_gap, gate_model

SIGMA = 0.03


def floor_pair(after_patch_rgb, seed=0, noise=0.005, from_after=False):
    """Two models of one textured floor (20 x 20 points, 1 cm jitter) whose after colours are the before partners'
    plus ``noise``; the after model's patch (instance 1: the points with x < 0.3) gets ``after_patch_rgb(colours,
    rng)`` of its partners' colours, or of its own noisy ones with ``from_after``. Returns what gate_model reads for
    the after model: gap, (own colours, partners' colours), ids, and the patch mask."""
    rng = np.random.default_rng(seed)
    u, v = np.meshgrid(np.linspace(0, 1, 20), np.linspace(0, 1, 20))
    base = np.stack([u.ravel(), v.ravel(), np.zeros(u.size)], -1)
    m0, m1 = (base + rng.normal(scale=0.01, size=base.shape) for _ in range(2))
    rgb0 = rng.uniform(0.2, 0.8, size=(len(m0), 3))  # a colourful texture
    (_, gap1), (_, idx1) = counterpart_gap([m0, m1], [np.full(len(m0), SIGMA), np.full(len(m1), SIGMA)],
                                           [np.ones(len(m0)), np.ones(len(m1))], 0.05, return_index=True)
    partner1 = rgb0[idx1]
    rgb1 = np.clip(partner1 + rng.normal(scale=noise, size=partner1.shape), 0, 1)
    patch = m1[:, 0] < 0.3
    rgb1[patch] = np.clip(after_patch_rgb((rgb1 if from_after else partner1)[patch], rng), 0, 1)
    return gap1, (rgb1, partner1), torch.as_tensor(patch.astype(np.int64)), patch


def gate_patch(gap1, shade, ids1, patch, th):
    """The after model's decision for the patch, every one of its Gaussians an anchor with dbar 0.5."""
    n = len(gap1)
    ev = ModelEvidence.zeros(n)
    rows = torch.nonzero(torch.as_tensor(patch)).reshape(-1)
    ev.count[rows] = 2.0
    ev.delta_sum[rows] = 1.0
    _, _, dec = gate_model(ev, ids1, torch.ones(n), th, 1, gap=gap1, shade_rgb=shade)
    return next(d for d in dec if d.instance == 1)


def unmarked_decision(model, instance, score, shading, colour=None):
    """An InstanceDecision of 4 Gaussians, all anchors, not changed, with the given gates' inputs."""
    return InstanceDecision(model=model, instance=instance, n_primitives=4, n_anchors=4, score=score, psi=1.0,
                            changed=False, geo_score=0.0, geo_psi=0.0, geo_mass=0.0, mean_wgeo=0.0,
                            n_plenoci_rays=0, geometric=False, vacancy=0.0, phi=1.0, shading=shading, colour=colour)


def report_stub(th, **lists):
    """The report.json keys that run._report_md reads, for thresholds ``th`` and the given unmarked lists."""
    return {"date": "now", "method": "plenoci", "before": "b", "after": "a", "thresholds_source": "global preset",
            "thresholds": th.to_dict(), "feature_backend": {"name": "fallback"},
            "mask_source": {"before": {}, "after": {}}, "oracle": False, "resolution": [4, 4], "sample_views": [],
            "evaluation_views": [], "device": "cpu", "gpu": None, "seconds": {}, "grouping": {"min_primitives": 32},
            "n_dropped_fragments": 0, **lists}
