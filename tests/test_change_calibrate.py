"""ns-plenoci-calibrate's own overfit estimate (change.grid.leave_one_out) on hand-made score tables."""

from plenoci_ns.change.grid import leave_one_out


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
