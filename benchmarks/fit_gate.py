"""Re-gate saved calib diffs off-line over a small grid of gating thresholds (grid.PairData.evaluate, the machinery of
ns-plenoci-calibrate), every key not on the grid at configs/change.yaml.

    python benchmarks/fit_gate.py OUT.json --grid tau_snr=0,3,4,5,6,7,8,10,12 TAG=PAIRS=DIFFS [TAG=PAIRS=DIFFS ...]

``TAG=PAIRS=DIFFS``: a name for the set, its split folder (<pair>/before, after) and the folder of its PlenoCI
diffs (<pair>_plenoci/evidence.pt, as benchmarks/score_pairs.py writes them); pairs without a diff there are not in
the set (a set may hold a subset of the split). Prints the mean mIoU over the change pairs and the max / mean FPR
over the no-change pairs per setting; writes every per-pair score to OUT.json, which benchmarks/loso_gate.py reads
(selection, leave-one-scene-out, per-set means). Used for candidates S (tau_snr) and P (tau_phi x phi_sigmas) of the
twenty-second session (benchmarks/results_decision_rules_*_s22_2026-12-23.md)."""
import argparse
import dataclasses
import itertools
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from plenoci_ns.change.gating import Thresholds  # noqa: E402
from plenoci_ns.scripts.calibrate import _given_diffs, _pair_names, load_pair  # noqa: E402


def load_sets(sets, skip_missing: bool):
    """[(tag, grid.PairData)] of every pair of each ``(tag, pairs folder, diffs folder)`` in ``sets``, loaded as
    ns-plenoci-calibrate loads them (``load_pair``). ``skip_missing``: a pair without a PlenoCI diff in its set's
    folder is not in the set (a set may hold a subset of the split); otherwise it is an error (``_given_diffs``)."""
    data = []
    for tag, pairs, diffs in sets:
        pairs, diffs = Path(pairs), Path(diffs)
        for n in _pair_names(pairs):
            if skip_missing and not (diffs / f"{n}_plenoci" / "evidence.pt").is_file():
                continue
            pd, _, _ = load_pair(n, pairs / n, _given_diffs(diffs, n), "cpu", "auto")
            data.append((tag, pd))
        print(f"{tag}: {sum(1 for t, _ in data if t == tag)} pairs from {pairs} ({diffs})", flush=True)
    return data


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("sets", nargs="+", metavar="TAG=PAIRS=DIFFS")
    ap.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2,...",
                    help="a Thresholds field and its values (repeatable; the grid is their product)")
    args = ap.parse_args(argv)
    fields = {f.name for f in dataclasses.fields(Thresholds)}
    grid = {}
    for g in args.grid:
        k, _, vals = g.partition("=")
        if k not in fields:
            ap.error(f"--grid {g}: {k!r} is not a Thresholds field ({sorted(fields)})")
        grid[k] = [float(v) for v in vals.split(",")]
    if not grid:
        ap.error("give at least one --grid KEY=V1,V2,...")
    data = load_sets([spec.split("=") for spec in args.sets], skip_missing=True)
    base = Thresholds()
    rows = []
    t0 = time.time()
    for vals in itertools.product(*grid.values()):
        setting = dict(zip(grid, vals))
        th = dataclasses.replace(base, **setting)
        pp = {f"{t}:{p.name}": p.evaluate(th, 0.5, 0.1, "channel_mean", 0.9, 1.0) for t, p in data}
        rows.append({**setting, "per_pair": pp})
        ch = [v["miou"] for v in pp.values() if v["kind"] == "change"]
        nc = [v["fpr_pct"] for v in pp.values() if v["kind"] != "change"]
        print(f"{setting}: mIoU {np.mean(ch):.4f} max FPR {max(nc, default=0):.3f} mean FPR "
              f"{np.mean(nc) if nc else 0:.3f} ({time.time() - t0:.0f} s)", flush=True)
    args.out.write_text(json.dumps(rows, indent=1, default=float))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
