"""The per-Gaussian trim (ours, ``Thresholds.trim_colour``, ``gating.kept_gaussians``): in a changed instance, a
Gaussian whose partner in the other model is within its own extent and has its colour kept its place and colour,
and is not marked; vacant Gaussians and recoloured ones stay marked."""

import numpy as np
import torch

from plenoci_ns.change.gating import kept_gaussians


def test_kept_gaussians_marks_only_those_that_kept_place_and_colour():
    rgb = np.array([[0.5, 0.5, 0.5]] * 5)
    partner = rgb.copy()
    partner[1] = [0.9, 0.1, 0.1]  # recoloured
    partner[4] = np.nan  # no partner
    gap = np.array([0.2, 0.2, 3.0, 0.2, 0.2])  # Gaussian 2: vacant (its partner 3 sigmas away)
    rgb[3] += 0.02  # a small difference, the pair's noise
    counted = torch.tensor([True, True, True, False, True])
    # D_t over counted Gaussians with a partner (0, 1, 2): (0 + 1.2 + 0) / 3 = 0.4
    same = kept_gaussians(rgb, partner, gap, counted, vacancy_radius=1.0, ratio=0.5).tolist()
    assert same == [True, False, False, False, False]  # 3 is not counted, 4 has no partner
    assert not kept_gaussians(rgb, partner, gap, counted, 1.0, 0.0).any()  # ratio 0: nothing is "kept"
    assert kept_gaussians(rgb, partner, np.full(5, 0.2), counted, 1.0, 0.5).tolist()[2]  # not vacant: kept


def test_coverage_without_the_trimmed_gaussians_renders_what_the_partial_marks_render():
    """PairData scores a decision as per-instance coverage x a per-instance indicator. With the trim an instance is
    marked in part; rendered without an instance channel for its unmarked (trimmed) Gaussians, the coverage gives
    exactly the masks of the per-Gaussian marks, and with them it does not."""
    import dataclasses

    from scenes import orbit_camera, random_scene

    from plenoci_ns.change.grid import instance_coverage, soft_masks_from_coverage
    from plenoci_ns.render import render

    g = random_scene(120, seed=3)
    ids = torch.arange(120) // 30  # four instances of 30
    g = dataclasses.replace(g, instance_ids=ids)
    marked = (ids == 1) | (ids == 2)
    trimmed = (ids == 1) & (torch.arange(120) % 3 == 0)  # a third of instance 1 kept place and colour
    marked &= ~trimmed
    cam = orbit_camera()
    truth = render(g, cam, features=marked.double()[:, None], backend="torch", culling="gsplat")["features"][..., 0]
    none = torch.zeros(120, dtype=torch.bool)
    g_cut = dataclasses.replace(g, instance_ids=torch.where(trimmed, torch.full_like(ids, -1), ids))
    cov = instance_coverage(g_cut, {"v": cam}, backend="torch")
    soft = soft_masks_from_coverage(cov, cov, g_cut, g_cut, (marked, none), (none, none))["v"][0]
    assert np.abs(soft - truth.numpy()).max() < 1e-5  # soft_masks_from_coverage works in float32
    cov_all = instance_coverage(g, {"v": cam}, backend="torch")
    naive = soft_masks_from_coverage(cov_all, cov_all, g, g, (marked, none), (none, none))["v"][0]
    assert np.abs(naive - truth.numpy()).max() > 1e-3
