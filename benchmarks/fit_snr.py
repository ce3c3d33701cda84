"""Candidate S of the twenty-second session (benchmarks/results_decision_rules_snr_s22_2026-12-23.md): re-gate saved
calib diffs off-line (grid.PairData.evaluate, as ns-plenoci-calibrate) over tau_snr, every other key at the preset.

    python benchmarks/fit_snr.py OUT.json TAG=PAIRS=DIFFS [TAG=PAIRS=DIFFS ...]

Prints mean mIoU over the change pairs and the max / mean FPR over the no-change pairs per setting; writes every
per-pair score to OUT.json (benchmarks/loso_snr.py reads it: selection, leave-one-scene-out, per-set means)."""
import sys, dataclasses, json, time, itertools
from pathlib import Path
import numpy as np
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from plenoci_ns.change.gating import Thresholds
from plenoci_ns.scripts.calibrate import _given_diffs, _pair_names, load_pair
sets = [a.split("=") for a in sys.argv[2:]]
out = Path(sys.argv[1])
data = []
for tag, pairs, diffs in sets:
    pairs, diffs = Path(pairs), Path(diffs)
    for n in _pair_names(pairs):
        if not (diffs / f"{n}_plenoci" / "evidence.pt").is_file():
            print(f"{tag}: {n} has no diff in {diffs}, not in this set", flush=True)  # sets hold a subset of the split
            continue
        pd, _, _ = load_pair(n, pairs / n, _given_diffs(diffs, n), "cpu", "auto")
        data.append((tag, pd))
print("pairs", len(data), flush=True)
base = Thresholds()
SNR = [0, 3, 4, 5, 6, 7, 8, 10, 12]
TI = [0.1]
rows = []
t0 = time.time()
for ti, snr in itertools.product(TI, SNR):
    th = dataclasses.replace(base, tau_inst=ti, tau_snr=float(snr))
    pp = {f"{t}:{p.name}": p.evaluate(th, 0.5, 0.1, "channel_mean", 0.9, 1.0) for t, p in data}
    rows.append({"tau_inst": ti, "tau_snr": snr, "per_pair": pp})
    ch = [v["miou"] for v in pp.values() if v["kind"] == "change"]; nc = [v["fpr_pct"] for v in pp.values() if v["kind"] != "change"]
    print(f"tau_inst {ti} tau_snr {snr}: mIoU {np.mean(ch):.4f} maxFPR {max(nc):.3f} meanFPR {np.mean(nc):.3f} ({time.time()-t0:.0f}s)", flush=True)
json.dump(rows, open(out, "w"), indent=1, default=float)
