"""Instance layer against ground truth (plenoci_ns.eval.instances): labels by dominant-primitive vote, per-object
purity / recall, merges into the background are caught."""

import numpy as np
import torch

from plenoci_ns.eval.instances import InstanceView, gaussian_gt_labels, instance_report, report_markdown
from plenoci_ns.render import render
from scenes import change_scene, ring_cameras


def _views(g, cams):
    views = []
    for k, cam in enumerate(cams):
        dom = render(g, cam, backend="torch")["dominant_id"]
        ids = torch.where(dom >= 0, g.instance_ids[dom.clamp(min=0)] + 1, torch.zeros_like(dom))  # 0: environment
        views.append(InstanceView(f"v{k}", cam, ids.numpy().astype(np.int64)))
    return views


def test_labels_recover_the_true_ids_and_scores_see_a_merge():
    g = change_scene(dtype=torch.float32)
    views = _views(g, ring_cameras(4, width=48, height_px=36))
    labels, mass = gaussian_gt_labels(g, views, backend="torch")
    seen = labels >= 0
    assert seen.sum() > 0.3 * len(g)
    # every Gaussian that dominates a pixel is labelled with its own object (ids shifted by one: 0 is environment)
    assert torch.equal(labels[seen], g.instance_ids[seen] + 1)
    assert (mass[~seen] == 0).all()

    truth = g.instance_ids + 1
    rep = instance_report(truth, labels, background_ids=[0, 1])
    assert rep["objects_scored"] == 2 and rep["objects_ok"] == 2
    assert rep["min_purity"] == 1.0 and rep["min_recall"] == 1.0 and not rep["any_merged_into_background"]

    merged = torch.where(truth == 2, torch.ones_like(truth), truth)  # box A (id 2) merged into the plane (id 1)
    rep = instance_report(merged, labels, background_ids=[0, 1])
    row = {r["id"]: r for r in rep["objects"]}
    assert row[2]["merged_into_background"] and not row[2]["ok"] and row[2]["purity"] < 0.5
    assert row[3]["ok"]
    assert rep["largest_instance_share"] > (truth == 1).float().mean()
    assert "| 2 |" in report_markdown(rep)

    split = truth.clone()
    idx = torch.nonzero(truth == 3)[:, 0]
    split[idx[: len(idx) // 2]] = 7  # box B split in two halves
    row = {r["id"]: r for r in instance_report(split, labels, background_ids=[0, 1])["objects"]}
    assert row[3]["recall"] < 0.8 and row[3]["purity"] == 1.0 and not row[3]["ok"]
