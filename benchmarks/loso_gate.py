"""Selection and leave-one-scene-out of a benchmarks/fit_gate.py JSON, by the rule of the twenty-second session's
decision files: the best mean mIoU over the change pairs among settings with FPR <= 0.05 % on *every* no-change
pair; ties to the first setting in grid order, or with ``--prefer KEY`` to the larger value of KEY (candidate S:
``--prefer tau_snr``); a scene is held out at every scale / model set together.

    python benchmarks/loso_gate.py OUT.json [--base KEY=V ...] [--prefer KEY]

``--base``: the row taken as the reference (default: the first row of the grid)."""
import argparse
import json

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("rows")
    ap.add_argument("--base", action="append", default=[], metavar="KEY=V")
    ap.add_argument("--prefer", default=None)
    ap.add_argument("--max-fpr-pct", type=float, default=0.05)
    args = ap.parse_args(argv)
    rows = json.load(open(args.rows))
    params = [k for k in rows[0] if k != "per_pair"]
    prefer = args.prefer
    keys = list(rows[0]["per_pair"])

    def scene(k):
        return k.split(":", 1)[1]

    def score(r, ks):
        ch = [r["per_pair"][k]["miou"] for k in ks if r["per_pair"][k]["kind"] == "change"]
        nc = [r["per_pair"][k]["fpr_pct"] for k in ks if r["per_pair"][k]["kind"] != "change"]
        return (float(np.mean(ch)) if ch else float("nan")), max(nc, default=0.0)

    def pick(ks):
        best = None
        for i, r in enumerate(rows):
            m, f = score(r, ks)
            if f > args.max_fpr_pct:
                continue
            if best is None or m > best[0] + 1e-12 or (prefer is not None and abs(m - best[0]) <= 1e-12
                                                       and r[prefer] > rows[best[1]][prefer]):
                best = (m, i)
        if best is None:
            worst = max(((k, r["per_pair"][k]["fpr_pct"]) for r in rows for k in ks
                         if r["per_pair"][k]["kind"] != "change"), key=lambda x: x[1], default=("-", 0.0))
            raise SystemExit(f"no setting has FPR <= {args.max_fpr_pct} % on every no-change pair (the highest: "
                             f"{worst[0]} {worst[1]:.3f} %); --max-fpr-pct raises the budget, outside the rule")
        return best[1]

    want = [b.partition("=")[::2] for b in args.base]
    base = next(r for r in rows if all(abs(r[k] - float(v)) < 1e-9 for k, v in want)) if want else rows[0]
    i = pick(keys)
    sel = {k: rows[i][k] for k in params}
    m, f = score(rows[i], keys)
    bm, bf = score(base, keys)
    print(f"reference {({k: base[k] for k in params})}: mIoU {bm:.4f}, max FPR {bf:.3f}")
    print(f"selected {sel}: mIoU {m:.4f}, max FPR {f:.3f}")
    held, picks = {}, []
    for s in sorted(set(map(scene, keys))):
        j = pick([k for k in keys if scene(k) != s])
        picks.append(tuple(rows[j][k] for k in params))
        for k in keys:
            if scene(k) == s:
                held[k] = rows[j]["per_pair"][k]
    ch = [v["miou"] for v in held.values() if v["kind"] == "change"]
    nc = [v["fpr_pct"] for v in held.values() if v["kind"] != "change"]
    print(f"leave-one-scene-out: mIoU {np.mean(ch):.4f}, max FPR {max(nc, default=0):.3f}; settings picked "
          f"{sorted(set(picks))} ({params})")
    for tag in sorted(set(k.split(":")[0] for k in keys)):
        ks = [k for k in keys if k.startswith(tag + ":")]
        print(f"  {tag}: reference {score(base, ks)[0]:.4f}, selected {score(rows[i], ks)[0]:.4f}")
    for k in keys:
        a, b = base["per_pair"][k], rows[i]["per_pair"][k]
        if abs((a.get("miou") or 0) - (b.get("miou") or 0)) > 1e-4 or abs(a["fpr_pct"] - b["fpr_pct"]) > 1e-9:
            print(f"    {k}: mIoU {a.get('miou')} -> {b.get('miou')}, FPR {a['fpr_pct']:.3f} -> {b['fpr_pct']:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
