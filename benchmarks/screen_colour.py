"""Screen (calib only) behind the colour test (BENCHMARKS.md "The colour test", thirty-first session): for every
instance with anchors and score >= 0.05 at the preset, its gates' inputs, per-view ray statistics, its surroundings'
change in both models, its shape, and D (mean |c - p|_1 / 3 of its Gaussians' SH-DC colours against their partners in
the other model) beside the model's D0 (median) and D0m (mean) -- with its truth, the GT-changed share of the
evaluation pixels it dominates (coverage >= 0.5).

    python benchmarks/screen_colour.py OUT.json TAG=PAIRS=DIFFS [TAG=PAIRS=DIFFS ...]   (as fit_gate.py's sets)"""
import json, sys, dataclasses
from pathlib import Path
import numpy as np, torch
sys.path.insert(0, str(Path(__file__).resolve().parent))
from fit_gate import load_sets
from plenoci_ns.change.gating import Thresholds
from plenoci_ns.change.detect import decide
from plenoci_ns.change.evidence import _covered
from scipy.spatial import cKDTree

th = Thresholds()
out = []
for tag, p in load_sets([s.split("=") for s in sys.argv[2:]], skip_missing=True):
    ev = p.evidence(0.5, 0.1, "channel_mean")
    ids, g0, g1, cov, geom = p.variant(1.0)
    d = decide(ev.models, ids, p.saved.opacity, th, geom, p.grouping)
    final = d.changed
    cfg = p.saved.evidence_config
    ov = p.saved.other_views
    # per view rows of edge rays (as pool_evidence)
    tabs = []
    for tab in p.saved.tables:
        delta = tab.delta(cfg.w_rgb, cfg.w_feat, cfg.rgb_error)
        er = tab.edge_rays(interior=cfg.interior_stride > 0)
        if cfg.min_other_views > 0 and ov is not None:
            er = er[_covered(tab.target_model, tab.target_id, ov, int(cfg.min_other_views))[er]]
        tabs.append((tab.target_model[er], tab.target_id[er], delta[er]))
    gs = (g0, g1)
    means = [g.means.detach().double().numpy() for g in gs]
    op = [g.opacity().detach().reshape(-1).double().numpy() for g in gs]
    keep = [o >= th.min_opacity for o in op]
    trees = [cKDTree(m) for m in means]
    dbar = []
    mus = []
    for t in (0, 1):
        e = ev.models[t]
        db = torch.where(e.count > 0, e.delta_sum / e.count.clamp_min(1), torch.zeros_like(e.delta_sum)).numpy()
        dbar.append(db)
        anc = (e.count.numpy() > 0) & (ids[t].numpy() >= 0)
        mus.append(float(np.median(db[anc])) if anc.any() else 0.0)
    D0 = []
    for t in (0, 1):
        pr = geom.partner_rgb[t]; ok = keep[t] & np.isfinite(pr).all(-1) & (ids[t].numpy() >= 0)
        D0.append(float(np.median(np.abs(geom.rgb[t][ok] - pr[ok]).sum(-1) / 3)))
        D0.append(float(np.mean(np.abs(geom.rgb[t][ok] - pr[ok]).sum(-1) / 3)))
    gt_small = {}
    for s, gt in p.gt.items():
        H, W = cov[0][s].shape[:2]
        yy = (np.arange(H) * gt.shape[0] // H); xx = (np.arange(W) * gt.shape[1] // W)
        gt_small[s] = gt[yy][:, xx]
    for dec in d.decisions:
        if dec.n_anchors == 0 or dec.score < 0.05:
            continue
        t, m = dec.model, dec.instance
        idt = ids[t].numpy()
        mine = (idt == m)
        # truth
        px = chg = 0
        for s, gt in gt_small.items():
            c = cov[t][s][..., m].float().numpy() if m < cov[t][s].shape[-1] else None
            if c is None: continue
            dom = (c >= 0.5) & (gt != 255)
            px += int(dom.sum()); chg += int((dom & ((gt == 1) | (gt == 2))).sum())
        share = chg / px if px else float('nan')
        # per-view rays
        vs = []
        for tm, ti, dl in tabs:
            sel = (tm == t) & (ti >= 0)
            sel2 = sel.clone(); sel2[sel] = torch.as_tensor(idt[ti[sel].numpy()] == m)
            if int(sel2.sum()) >= 1:
                vs.append((int(sel2.sum()), float(dl[sel2].mean()) - mus[t]))
        nr = np.array([v[0] for v in vs]); vd = np.array([v[1] for v in vs])
        nv3 = int((nr >= 3).sum())
        hot = vd[nr >= 3] >= 0.1 if nv3 else np.array([])
        top_share = float(nr.max() / nr.sum()) if len(nr) else 0
        wmed = float(np.median(np.repeat(vd, nr))) if len(nr) else 0
        # partner region: other model's anchors among the 8 nearest of each member (counted)
        mem = np.nonzero(mine & keep[t])[0]
        o = 1 - t
        _, nn = trees[o].query(means[t][mem], k=8)
        nn = np.unique(nn.reshape(-1))
        oanc = nn[(ev.models[o].count.numpy()[nn] > 0)]
        reg_o = float(dbar[o][oanc].mean() - mus[o]) if len(oanc) else float('nan')
        reg_o_frac = len(oanc) / max(len(nn), 1)
        # same model surroundings outside the instance
        _, nn2 = trees[t].query(means[t][mem], k=16)
        nn2 = np.unique(nn2.reshape(-1)); nn2 = nn2[idt[nn2] != m]
        sanc = nn2[(ev.models[t].count.numpy()[nn2] > 0)]
        reg_s = float(dbar[t][sanc].mean() - mus[t]) if len(sanc) else float('nan')
        # shape: PCA of counted members
        P = means[t][mem]
        ev3 = np.sort(np.linalg.eigvalsh(np.cov(P.T))) if len(P) > 3 else np.zeros(3)
        flat = float(np.sqrt(max(ev3[0], 0) / max(ev3[2], 1e-12)))
        ext = float(np.sqrt(max(ev3[2], 0)))
        c = geom.rgb[t][mem]; pr = geom.partner_rgb[t][mem]; okp = np.isfinite(pr).all(-1)
        dd = np.abs(c[okp] - pr[okp]).sum(-1) / 3
        D = float(dd.mean()) if len(dd) else float('nan'); Dmed = float(np.median(dd)) if len(dd) else float('nan')
        gp = geom.gap[t][mem]
        D_near = float(dd[gp[okp] <= 1.0].mean()) if (gp[okp] <= 1.0).any() else float('nan')
        fin = bool(final[t][torch.as_tensor(mine)].any())
        out.append(dict(tag=tag, pair=p.name, model=t, inst=m, n=int(mine.sum()), nanc=dec.n_anchors, score=dec.score,
                        psi=dec.psi, phi=dec.phi, vac=dec.vacancy, q=dec.shading, changed=dec.changed, final=fin,
                        geo=dec.geometric, px=px, share=share, nviews=len(vs), nv3=nv3,
                        hotfrac=float(hot.mean()) if len(hot) else 0.0, top_share=top_share, wmed=wmed,
                        reg_o=reg_o, reg_o_frac=reg_o_frac, reg_s=reg_s, D=D, Dmed=Dmed, D0=D0[2*t], D0m=D0[2*t+1], D_near=D_near, flat=flat, ext=ext, mu=mus[t]))
        r = out[-1]
        print(f"{tag}:{p.name} {t}:{m} n {r['n']} anc {r['nanc']} s {r['score']:.3f} phi {r['phi']:.2f} q {r['q']:.2f} "
              f"vac {r['vac']:.2f} ch {int(r['changed'])}{int(fin)} share {share:.2f} px {px} nv {len(vs)}/{nv3} hot {r['hotfrac']:.2f} "
              f"D {D:.3f} Dm {Dmed:.3f} Dn {D_near:.3f} top {top_share:.2f} wmed {wmed:.3f} reg_o {reg_o:.3f} ({reg_o_frac:.2f}) reg_s {reg_s:.3f} flat {flat:.3f} ext {ext:.3f}", flush=True)
Path(sys.argv[1]).write_text(json.dumps(out, indent=0, default=float))
