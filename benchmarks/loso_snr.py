"""Selection and leave-one-scene-out of a benchmarks/fit_snr.py JSON (the rule of
benchmarks/results_decision_rules_snr_s22_2026-12-23.md: best mean mIoU with FPR <= 0.05 % on every no-change pair,
ties to the larger value; a scene is held out at every scale together).

    python benchmarks/loso_snr.py OUT.json [KEY]"""
import json, numpy as np, sys
rows = json.load(open(sys.argv[1])); key = sys.argv[2] if len(sys.argv) > 2 else "tau_snr"
keys = list(rows[0]["per_pair"])
scene = lambda k: k.split(":")[1]
def score(r, ks):
    ch = [r["per_pair"][k]["miou"] for k in ks if r["per_pair"][k]["kind"] == "change"]
    nc = [r["per_pair"][k]["fpr_pct"] for k in ks if r["per_pair"][k]["kind"] != "change"]
    return (np.mean(ch) if ch else np.nan), (max(nc) if nc else 0.0)
def pick(ks):
    best = None
    for i, r in enumerate(rows):
        m, f = score(r, ks)
        if f > 0.05: continue
        if best is None or m > best[0] + 1e-12 or (abs(m - best[0]) <= 1e-12 and r[key] > rows[best[1]][key]): best = (m, i)
    return best[1]
i = pick(keys); print("selected", {k: rows[i][k] for k in rows[i] if k != "per_pair"}, "pooled", score(rows[i], keys))
held = {}
for s in sorted(set(map(scene, keys))):
    ks = [k for k in keys if scene(k) != s]; j = pick(ks)
    for k in keys:
        if scene(k) == s: held[k] = (rows[j]["per_pair"][k], rows[j][key])
ch = [v["miou"] for v, _ in held.values() if v["kind"] == "change"]; nc = [v["fpr_pct"] for v, _ in held.values() if v["kind"] != "change"]
print("LOSO mIoU %.4f max FPR %.3f; picks %s" % (np.mean(ch), max(nc), sorted(set(t for _, t in held.values()))))
base = rows[0]
for tag in sorted(set(k.split(":")[0] for k in keys)):
    ks = [k for k in keys if k.startswith(tag + ":")]
    print(tag, "base %.4f sel %.4f" % (score(base, ks)[0], score(rows[i], ks)[0]))
for k in keys:
    a, b = base["per_pair"][k], rows[i]["per_pair"][k]
    if abs((a.get("miou") or 0) - (b.get("miou") or 0)) > 1e-4 or a["fpr_pct"] != b["fpr_pct"]:
        print("  ", k, a.get("miou"), "->", b.get("miou"), "fpr", a["fpr_pct"], b["fpr_pct"])
