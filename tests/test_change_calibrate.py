"""ns-plenoci-calibrate's own overfit estimate (change.grid.leave_one_out) on hand-made score tables."""

import numpy as np
import pytest

from plenoci_ns.change.grid import _select, leave_one_out, neighbourhood_mean


def test_leave_one_out_scores_each_pair_with_the_setting_fitted_on_the_others():
    names = ["a", "b", "c", "quiet"]
    # per setting: (mIoU per pair, FPR per no-change pair); setting 0 fits a and b, setting 1 fits c only,
    # setting 2 is best on every change pair but fires on the no-change pair (over the 0.05 % budget)
    per_setting = [([0.9, 0.8, 0.1, None], [None, None, None, 0.0]),
                   ([0.2, 0.3, 0.95, None], [None, None, None, 0.01]),
                   ([1.0, 1.0, 1.0, None], [None, None, None, 2.0])]
    loo = leave_one_out(per_setting, names, max_fpr_pct=0.05)
    pp = loo["per_pair"]
    # held-out a: fitted on b, c, quiet -> setting 1 ((0.3 + 0.95) / 2 = 0.625 > setting 0's 0.45; 2 over budget)
    assert pp["a"]["setting"] == 1 and abs(pp["a"]["miou"] - 0.2) < 1e-12
    assert pp["b"]["setting"] == 1 and abs(pp["b"]["miou"] - 0.3) < 1e-12
    assert pp["c"]["setting"] == 0 and abs(pp["c"]["miou"] - 0.1) < 1e-12
    # held-out quiet: no FPR evidence left, every setting is within budget -> the best mIoU, setting 2
    assert pp["quiet"]["setting"] == 2 and pp["quiet"]["fpr_pct"] == 2.0 and pp["quiet"]["miou"] is None
    assert abs(loo["miou"] - (0.2 + 0.3 + 0.1) / 3) < 1e-12 and loo["fpr_pct"] == 2.0


def test_neighbourhood_mean_leaves_cells_outside_the_grid_out():
    J = np.arange(6, dtype=float).reshape(2, 3)
    S = neighbourhood_mean(J)
    # corner (0,0): itself, (0,1), (1,0), (1,1) -> mean of 0, 1, 3, 4
    assert abs(S[0, 0] - (0 + 1 + 3 + 4) / 4) < 1e-12
    # (0,1): the whole 2x3 grid
    assert abs(S[0, 1] - J.mean()) < 1e-12
    assert np.allclose(neighbourhood_mean(np.ones((3, 1, 4))), 1.0)


def test_smoothed_selection_prefers_a_plateau_to_a_knife_edge_optimum():
    # one threshold axis of 7 values, two change pairs and one no-change pair; setting 6 (the grid's edge) is the
    # best in sample, but its neighbour 5 is poor; settings 1-3 form a plateau just below it
    m = [0.1, 0.80, 0.82, 0.80, 0.2, 0.3, 0.9]
    per_setting = [([v, v, None], [None, None, 0.0]) for v in m]
    M = np.array([[np.nan if x is None else x for x in a] for a, _ in per_setting])
    F = np.array([[np.nan if x is None else x for x in b] for _, b in per_setting])
    cols = np.arange(3)
    assert _select(M, F, cols, 0.05, "best", [7]) == 6
    assert _select(M, F, cols, 0.05, "smoothed", [7]) == 2
    # a setting over the FPR budget is never chosen, and drags its neighbours' smoothed objective down
    F[2, 2] = 1.0
    assert _select(M, F, cols, 0.05, "smoothed", [7]) not in (1, 2, 3)
    assert loo_selection_is_used(per_setting)


def loo_selection_is_used(per_setting):
    """leave_one_out applies the same selection rule as the fit."""
    a = leave_one_out(per_setting, ["a", "b", "quiet"], 0.05, "best", [7])
    b = leave_one_out(per_setting, ["a", "b", "quiet"], 0.05, "smoothed", [7])
    return a["per_pair"]["a"]["setting"] == 6 and b["per_pair"]["a"]["setting"] == 2


def test_calibrate_refuses_an_unknown_grid_key_before_any_work(tmp_path):
    import pytest

    from plenoci_ns.scripts.calibrate import CalibrateConfig, CalibrateError, main

    with pytest.raises(CalibrateError, match=r"--grid: unknown key\(s\) \['tau_bogus'\]"):
        main(CalibrateConfig(pairs=tmp_path / "nowhere", output=tmp_path / "p.yaml", grid={"tau_bogus": (1.0,)}))
    assert not (tmp_path / "p.yaml").exists()


def test_leave_one_out_with_groups_holds_a_scene_out_of_every_split_together():
    # the same scenes "a" and "b" at two model scales (4 columns); setting 0 is far better on a (both scales),
    # setting 1 a little better on b. Held out pair by pair, a@96 is scored with the setting a@128 helped to pick.
    names = ["96/a", "96/b", "128/a", "128/b"]
    per_setting = [([0.9, 0.5, 0.9, 0.5], [None] * 4), ([0.0, 0.6, 0.0, 0.6], [None] * 4)]
    by_pair = leave_one_out(per_setting, names, 0.05)
    by_scene = leave_one_out(per_setting, names, 0.05, groups=["a", "b", "a", "b"])
    assert by_pair["per_pair"]["96/a"]["setting"] == 0  # a@128 still in the fit: it picks a's own best
    assert by_scene["per_pair"]["96/a"]["setting"] == 1 and by_scene["per_pair"]["128/a"]["setting"] == 1
    assert by_scene["per_pair"]["96/b"]["setting"] == 0
    assert abs(by_scene["miou"] - (0.0 + 0.5 + 0.0 + 0.5) / 4) < 1e-12
    with pytest.raises(ValueError, match="groups"):
        leave_one_out(per_setting, names, 0.05, groups=["a", "b"])
    # one scene (at two scales): nothing is left to fit on, so no held-out estimate -- not setting 0's score
    one = leave_one_out(per_setting, names[::2], 0.05, groups=["a", "a"])
    assert one["miou"] is None and one["fpr_pct"] is None
    assert all(v == {"miou": None, "fpr_pct": None, "setting": None} for v in one["per_pair"].values())


def test_calibrate_refuses_mismatched_split_and_diff_counts_before_any_work(tmp_path):
    from plenoci_ns.scripts.calibrate import CalibrateConfig, CalibrateError, calib_sets, main

    a, b = tmp_path / "s96" / "calib", tmp_path / "s128" / "calib"
    with pytest.raises(CalibrateError, match="--diffs: 1 folder"):
        main(CalibrateConfig(pairs=(a, b), diffs=(tmp_path / "d",), output=tmp_path / "p.yaml"))
    assert not (tmp_path / "p.yaml").exists()
    sets = calib_sets(CalibrateConfig(pairs=(a, b), diffs=(tmp_path / "d96", tmp_path / "d128")))
    assert [s.label for s in sets] == ["s96", "s128"] and sets[1].diffs == tmp_path / "d128"
    one = calib_sets(CalibrateConfig(pairs=a, runs=tmp_path / "r"))  # one Path, as the Python API passes it
    assert len(one) == 1 and one[0].label == "" and one[0].runs == tmp_path / "r"


def test_classification_leave_one_out_scores_each_scene_with_the_rows_best_on_the_others():
    from plenoci_ns.change.grid import classification_leave_one_out

    names = ["96/a", "96/b", "128/a", "128/b", "96/quiet"]
    # row 0 classifies a perfectly and b badly, row 1 the other way round but a little worse on a
    rows = [[1.0, 0.4, 1.0, 0.5, None], [0.7, 0.9, 0.7, 0.9, None]]
    loo = classification_leave_one_out(rows, names, ["a", "b", "a", "b", "quiet"])
    pp = loo["per_pair"]
    assert pp["96/a"]["row"] == 1 and pp["128/a"]["row"] == 1  # chosen on b alone
    assert pp["96/b"]["row"] == 0 and pp["128/b"]["row"] == 0  # chosen on a alone
    assert "96/quiet" not in pp  # no classified change: no balanced accuracy to estimate
    assert abs(loo["balanced_accuracy"] - (0.7 + 0.4 + 0.7 + 0.5) / 4) < 1e-12


def test_a_repeated_grid_flag_keeps_every_key():
    import tyro

    from plenoci_ns.scripts.calibrate import CalibrateConfig

    cfg = tyro.cli(CalibrateConfig, args=["--pairs", "a", "b", "--grid", "tau_inst", "0.1", "0.2", "--grid",
                                          "tau_mask", "0.5"])
    assert cfg.grid == {"tau_inst": (0.1, 0.2), "tau_mask": (0.5,)}
    assert [str(p) for p in cfg.pairs] == ["a", "b"]


def test_pair_data_memo_follows_a_changed_grouping(monkeypatch):
    # PairData.evaluate memoises per setting; a caller that swaps the grouping (pd.grouping = ...) must get the
    # new grouping's decision, not the memoised one of the old (the decision itself is stubbed: what it returns
    # depends on the grouping it is given)
    import types

    from plenoci_ns.change import grid
    from plenoci_ns.change.changes import GroupingConfig
    from plenoci_ns.change.gating import Thresholds

    pd = object.__new__(grid.PairData)
    pd.kind, pd.masks_2d, pd.largest_share, pd.saved = "change", None, 0.0, types.SimpleNamespace(opacity=None)
    pd._memo, pd._soft, pd._pooled = {}, grid.OrderedDict(), {}
    pd.evidence = lambda *a: types.SimpleNamespace(models=None)
    pd.variant = lambda s: (None, None, None, (None, None), None)
    pd.trimmed_variant = lambda s, th: None  # the preset's trim: nothing trimmed in this stub
    monkeypatch.setattr(grid, "decide", lambda *a: types.SimpleNamespace(changed=a[-1].min_primitives, geometric=None))
    monkeypatch.setattr(grid, "soft_masks_from_coverage", lambda c0, c1, g0, g1, changed, geo: changed)
    monkeypatch.setattr(grid, "classes_from_soft", lambda soft, tau_mask: soft)
    pd._score = lambda cls: {"kind": "change", "miou": float(cls)}
    pd.grouping = GroupingConfig(min_primitives=32)
    assert pd.evaluate(Thresholds(), 0.5, 0.1, "channel_mean")["miou"] == 32
    pd.grouping = GroupingConfig(min_primitives=8)
    assert pd.evaluate(Thresholds(), 0.5, 0.1, "channel_mean")["miou"] == 8
