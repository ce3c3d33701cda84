"""Fit the detection gate -- the instance score's form (score_prior k, score_relative r; plenoci_ns/change/gating.py)
with tau_inst and tau_anc -- on one or more calib sets at once, by ns-plenoci-calibrate's off-line re-gating.

    python benchmarks/fit_score_form.py --set <suite>/calib <scored>/diff [--set <suite128>/calib <scored128>/diff]
        --report <dir>

Each ``--set PAIRS DIFFS`` is a calib split and the PlenoCI diffs made on its models (``score_pairs.py --suite``
writes them as ``<out>/diff*/<pair>_plenoci`` with evidence.pt). The same scenes at two model scales may be given
as two sets: the fit then needs one setting that works on both. Every setting of the grid below is scored on what
the diff would write (``grid.PairData.evaluate``: decision, grouping, masks from the instance coverage, the other
thresholds at the global preset's values): mean binary mIoU over all change pairs of all sets, mean FPR over their
no-change pairs. Selection (as ns-plenoci-calibrate's 'best'): the highest mIoU within the FPR budget. Reported per
form and over the union of forms, each with its leave-one-scene-out estimate (a scene held out at every scale
together, so a scene never helps to pick the setting it is scored with).

Fit on calib sets only: the report says which sets it read, and the preset's provenance must name them.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's plenoci_ns, not an installed one
from _report import publish, stamp  # noqa: E402 - the benchmarks folder is not a package

from plenoci_ns.change.gating import Thresholds  # noqa: E402
from plenoci_ns.change.grid import _score_arrays, _select, leave_one_out  # noqa: E402
from fit_gate import load_sets  # noqa: E402 - same folder

FORMS = [(0.0, 0.0), (5.0, 0.0), (10.0, 0.0), (0.0, 1.0), (5.0, 1.0), (10.0, 1.0)]
"""(score_prior, score_relative) searched; (0, 0) is the paper's plain mean over anchors."""
TAU_INST = [0.03, 0.05, 0.08, 0.1, 0.12, 0.15, 0.18, 0.2, 0.25, 0.3]
TAU_ANC = [0.02, 0.05, 0.1, 0.2]


class _Table:
    """The scores of every setting (rows) on every pair (columns, ``keys`` = (set, pair name)) as grid's
    [settings, pairs] mIoU / FPR arrays, so that selection is ns-plenoci-calibrate's own rule (``grid._select``)."""

    def __init__(self, rows, keys):
        self.rows, self.keys = rows, keys
        self.M, self.F = _score_arrays([([r["per_pair"][k].get("miou") for k in keys],
                                         [r["per_pair"][k]["fpr_pct"] if r["per_pair"][k]["kind"] == "no-change"
                                          else None for k in keys]) for r in rows])

    def cols(self) -> np.ndarray:
        return np.arange(len(self.keys), dtype=np.int64)

    def means(self, i: int, cols: np.ndarray):
        """(mean mIoU over the change pairs, mean FPR % over the no-change pairs) of row ``i`` on ``cols``."""
        m, f = self.M[i, cols], self.F[i, cols]
        return (float(np.nanmean(m)) if np.isfinite(m).any() else None,
                float(np.nanmean(f)) if np.isfinite(f).any() else None)

    def pick(self, max_fpr: float, forms=None) -> int:
        """Row selected on every pair, among the rows of ``forms``."""
        idx = np.array([i for i, r in enumerate(self.rows)
                        if forms is None or (r["score_prior"], r["score_relative"]) in forms], dtype=np.int64)
        return int(idx[_select(self.M[idx], self.F[idx], self.cols(), max_fpr, "best")])

    def loso(self, max_fpr: float, forms=None):
        """Leave-one-scene-out among the rows of ``forms``: grid.leave_one_out with the scene (pair name) as the
        group, so each scene is scored, at every scale, with the row picked on the other scenes."""
        idx = [i for i, r in enumerate(self.rows) if forms is None or (r["score_prior"], r["score_relative"]) in forms]
        per_setting = [([None if np.isnan(v) else float(v) for v in self.M[i]],
                        [None if np.isnan(v) else float(v) for v in self.F[i]]) for i in idx]
        res = leave_one_out(per_setting, [f"{s}:{n}" for s, n in self.keys], max_fpr, "best",
                            groups=[n for _, n in self.keys])
        return res["miou"], res["fpr_pct"]


def _num(v) -> str:
    """A table cell: three decimals, or why there is no number (no change pair, no no-change pair, or a single
    scene, which leaves leave-one-scene-out nothing to fit on)."""
    return "n/a" if v is None else f"{v:.3f}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--set", nargs=2, action="append", metavar=("PAIRS", "DIFFS"), required=True,
                    help="a calib split folder and the folder of its PlenoCI diffs (<pair>_plenoci/evidence.pt)")
    ap.add_argument("--max-fpr-pct", type=float, default=0.05)
    ap.add_argument("--report", type=Path, default=None)
    args = ap.parse_args(argv)
    device, date, cmd = stamp(argv, False)
    data = load_sets([(k, pairs, diffs) for k, (pairs, diffs) in enumerate(args.set)], skip_missing=False)
    base = Thresholds()
    rows = []
    t0 = time.time()
    for (k, r), ti, ta in itertools.product(FORMS, TAU_INST, TAU_ANC):
        th = dataclasses.replace(base, tau_inst=ti, tau_anc=ta, score_prior=k, score_relative=r)
        per_pair = {}
        for s, p in data:
            per_pair[(s, p.name)] = p.evaluate(th, 0.5, 0.1, "channel_mean", 0.9, 1.0)
        rows.append({"score_prior": k, "score_relative": r, "tau_inst": ti, "tau_anc": ta, "per_pair": per_pair})
    print(f"[fit_score_form] {len(rows)} settings x {len(data)} pairs in {time.time() - t0:.0f} s", flush=True)
    lines = [f"Detection fit over the score's form ({date}, {device}; `{cmd}`)", "",
             f"sets: {[s for s, _ in args.set]}; FPR budget {args.max_fpr_pct} %", "",
             "| form (k, r) | selected tau_inst / tau_anc | mIoU (change pairs) | FPR % (no-change) | "
             "leave-one-scene-out mIoU / FPR % |", "|---|---|---|---|---|"]
    table = _Table(rows, [(s, p.name) for s, p in data])
    every = table.cols()
    summary = {}
    for form in FORMS + [None]:
        i = table.pick(args.max_fpr_pct, None if form is None else [form])
        m, f = table.means(i, every)
        lm, lf = table.loso(args.max_fpr_pct, None if form is None else [form])
        name = "union of forms" if form is None else f"k={form[0]:g}, r={form[1]:g}"
        sel = rows[i]
        lines.append(f"| {name} | {sel['tau_inst']} / {sel['tau_anc']} (k={sel['score_prior']:g}, "
                     f"r={sel['score_relative']:g}) | {_num(m)} | {_num(f)} | {_num(lm)} / {_num(lf)} |")
        summary[name] = {"selected": {kk: sel[kk] for kk in ("score_prior", "score_relative", "tau_inst", "tau_anc")},
                         "miou": m, "fpr_pct": f, "loso_miou": lm, "loso_fpr_pct": lf,
                         "per_pair": {f"{args.set[s][0]}:{n}": {kk: v for kk, v in x.items() if kk != "path"}
                                      for (s, n), x in sel["per_pair"].items()}}
    payload = {"device": device, "date": date, "command": cmd, "sets": args.set, "max_fpr_pct": args.max_fpr_pct,
               "summary": summary,
               "rows": [{**{kk: r[kk] for kk in ("score_prior", "score_relative", "tau_inst", "tau_anc")},
                         **dict(zip(("miou", "fpr_pct"), table.means(i, every)))} for i, r in enumerate(rows)]}
    publish("\n".join(lines), args.report, "fit_score_form.md", "fit_score_form.json", payload)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
