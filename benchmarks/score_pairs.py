"""Score ns-plenoci-diff and the two baselines on every scene pair of a folder or a suite, with the field's protocol.

    python benchmarks/score_pairs.py --pairs data/synth --out /tmp/score --report $OUT [--steps 3000]
    python benchmarks/score_pairs.py --suite data/suite --split both --out /tmp/score --report $OUT [--steps 400]

Suite mode (what ``ns-plenoci-synth --suite`` writes): the whole suite is validated first (``validate_suite``:
every listed pair present, ground truth present, resolutions and frames as in suite.json; one-line error naming the
pair), before any training. Then every pair of the chosen split(s) is trained, diffed and scored as below, and the
report has one table per change type with the calib and test splits side by side (PlenoCI, pairwise2d and primitive
from the same run): mean binary mIoU on change pairs, mean FPR (% of scored pixels) on no-change and relit pairs,
mean geo/app balanced accuracy; plus a per-pair table. Only the calib figures may be used to fit anything.

For each ``<pairs>/<name>/`` in the scene-pair layout (``../shared/spec/scene-pair-format.md``; e.g. what
``ns-plenoci-synth`` writes): trains plenoci-splat on ``before/`` and ``after/`` (classical masks, no ground truth:
not an oracle; gsplat on CUDA, the reference renderer on CPU), runs ``ns-plenoci-diff`` with the global threshold
preset (``configs/change.yaml``) and the weight-free fallback features (no DINOv2 weights can be had here), runs
the baselines ``pairwise2d`` and ``primitive`` on the same models and views, and scores all three with
``evaluate_scene`` (``ns-plenoci-eval``). Pairs whose ground truth has no changed pixel are scored by their false
positive rate. Writes ``score_pairs.md`` and ``score_pairs.json`` (suite mode: ``score_suite.md`` / ``.json``) into
``--report`` (default ``<out>/report``, ``<out>/report_reused...`` for a rescore, named as its diffs' folder).
"""

from __future__ import annotations

import argparse
import hashlib
import json
from dataclasses import replace
import os
import sys
import time
from pathlib import Path

from _report import pin_cpu_kernels, publish, stamp

pin_cpu_kernels()  # before torch is imported: the same CPU kernels on every machine


def train(capture: Path, out: Path, steps: int, cap_max: int, device: str, reuse: bool = False, name: str | None = None,
          mask_mode: str | None = None, mask_set: dict | None = None, seed: int = 0) -> Path:
    from plenoci_ns.splat.config import tiny_trainer_config, train as run

    name = name or f"{capture.parent.name}_{capture.name}"
    if reuse:
        # a run counts as done only with a checkpoint: a training cut short (a time limit) leaves config.yml alone
        done = sorted(c for c in (out / name / "plenoci-splat").glob("*/config.yml")
                      if any((c.parent / "nerfstudio_models").glob("*.ckpt")))
        if done:
            print(f"[score_pairs] reusing {done[-1]}", flush=True)
            return done[-1]
    cfg = tiny_trainer_config(capture, out, steps, device=device, renderer="auto")
    cfg.pipeline.model.cap_max = cap_max
    cfg.pipeline.model.seed = seed
    if mask_mode is not None:
        cfg.pipeline.datamanager.masks.classical_mode = mask_mode
    for k, v in (mask_set or {}).items():
        cfg.pipeline.datamanager.masks = replace(cfg.pipeline.datamanager.masks, **{k: v})
    if "ply_file_path" not in json.loads((capture / "transforms.json").read_text()):
        print(f"[score_pairs] WARNING {capture} has no point cloud (ply_file_path): the model starts from "
              f"{cfg.pipeline.model.num_random} random Gaussians, not --cap-max {cap_max}; add one with "
              "`ns-plenoci-synth --suite --add-points N` (suites) or `--points N` (fixed pairs)", flush=True)
    cfg.experiment_name = name
    return run(cfg)


METHODS = ("plenoci", "pairwise2d", "primitive")
METHOD_LABEL = {"plenoci": "PlenoCI", "pairwise2d": "2D", "primitive": "primitive"}


def score_pair(pair: Path, run_name: str, args, dev: str) -> dict:
    """Train both captures of one pair, diff with each method, score against after/change."""
    from plenoci_ns.change.evidence import EvidenceConfig
    from plenoci_ns.change.run import DiffCommandConfig, run_diff
    from plenoci_ns.eval.metrics import evaluate_scene

    t = time.time()
    runs = {s: train(pair / s, args.out / "runs", args.steps, args.cap_max, dev, args.reuse_runs, name=f"{run_name}_{s}",
                     mask_mode=args.mask_mode, mask_set=args.mask_set, seed=args.train_seed) for s in ("before", "after")}
    row = {"pair": run_name, "train_s": round(time.time() - t, 1)}
    for method in ("plenoci", *args.baselines):
        out = args.out / _variant_dir(args, "diff") / f"{run_name}_{method}"
        extra = {"thresholds": args.thresholds} if args.thresholds is not None else {}
        if args.evidence_set:
            extra["evidence"] = EvidenceConfig(**args.evidence_set)
        if args.plenoci_set:  # configs/plenoci.yaml fields replaced for these diffs
            from plenoci_ns.plenoptic import default_config

            extra["plenoci"] = replace(default_config(), **args.plenoci_set)
        run_diff(DiffCommandConfig(before=runs["before"], after=runs["after"], output=out, overwrite=True,
                                   device=dev, method=method, features=args.features, **extra))
        ev = evaluate_scene(out, pair / "after" / "change")
        rep = json.loads((out / "report.json").read_text())
        r = {"kind": ev["kind"], "seconds": rep["seconds"].get("total")}
        if ev["kind"] == "change":
            r["mIoU"] = ev["binary"]["headline"]["mIoU"]
            r["F1"] = ev["binary"]["headline"]["F1"]
            r["balanced_accuracy"] = ev["classification"].get("balanced_accuracy")
        else:
            r["fpr_pct"] = ev["false_positive_rate"]["binary_pct"]
        row[method] = r
        print(f"[score_pairs] {run_name} {method}: {r}", flush=True)
    return row


def _score_job(pair: Path, name: str, extra: dict, args, dev: str) -> dict:
    row = score_pair(pair, name, args, dev)
    row.update(extra)
    return row


def _score_all(jobs: list, args, dev: str) -> tuple[list[dict], list[str]]:
    """Score every (pair, name, extra) job, ``args.jobs`` at a time; returns (rows in job order, failures)."""
    if args.jobs <= 1:
        return [_score_job(*j, args, dev) for j in jobs], []
    import multiprocessing as mp
    import traceback
    from concurrent.futures import ProcessPoolExecutor

    rows: dict = {}
    failed: list[str] = []
    with ProcessPoolExecutor(max_workers=args.jobs, mp_context=mp.get_context("spawn")) as ex:
        futs = {ex.submit(_score_job, *j, args, dev): j[1] for j in jobs}
        for fut, name in futs.items():
            try:
                rows[name] = fut.result()
            except Exception as e:  # noqa: BLE001 - one bad pair must not lose the others' scores; reported below
                failed.append(f"{name}: {type(e).__name__}: {e}")
                print(f"[score_pairs] {name} FAILED:\n{''.join(traceback.format_exception(e))}", flush=True)
    return [rows[j[1]] for j in jobs if j[1] in rows], failed


def _f(x, d=3):
    return "-" if x is None else f"{x:.{d}f}"


def _mean(xs):
    xs = [x for x in xs if x is not None]
    return (sum(xs) / len(xs), len(xs)) if xs else (None, 0)


def suite_tables(rows: list[dict], splits: list[str]) -> tuple[str, dict]:
    """Per change type, both splits side by side: mean mIoU (change pairs) or FPR % (no-change/relit), mean geo/app
    balanced accuracy; returns (markdown, summary dict)."""
    from plenoci_ns.data.synth_suite import CHANGE_TYPES

    summary: dict = {}
    hdr = "| change type | metric | " + " | ".join(f"{sp} n | " + " | ".join(f"{sp} {METHOD_LABEL[m]}" for m in METHODS) for sp in splits) + " |"
    sep = "|---|---|" + "|".join(["---"] * (len(splits) * (1 + len(METHODS)))) + "|"
    lines = ["Means per change type (binary mIoU on change pairs; false-positive rate, % of scored pixels, on pairs "
             "without change; the calib split is the only one thresholds may be fitted on):", "", hdr, sep]
    bal_lines = ["", "Geo/app balanced accuracy (mean over the change pairs where it is defined):", "", hdr, sep]
    from plenoci_ns.data.synth_suite import NUISANCES

    NO = ("none", "relit")
    groups = [(ct, ct in NO, lambda r, ct=ct: r["change_type"] == ct) for ct in CHANGE_TYPES]
    groups += [("all change pairs", False, lambda r: r["change_type"] not in NO),
               ("all pairs without change", True, lambda r: r["change_type"] in NO)]
    for nu in NUISANCES:  # the same pairs again, by nuisance
        groups += [(f"change pairs with {nu}", False, lambda r, nu=nu: r["change_type"] not in NO and nu in r["nuisances"]),
                   (f"no-change pairs with {nu}", True, lambda r, nu=nu: r["change_type"] in NO and nu in r["nuisances"])]
    groups += [("change pairs without nuisance", False, lambda r: r["change_type"] not in NO and not r["nuisances"]),
               ("no-change pairs without nuisance", True, lambda r: r["change_type"] in NO and not r["nuisances"])]
    for label, nochange, pred in groups:
        key = "fpr_pct" if nochange else "mIoU"
        cells, bal_cells, any_rows = [], [], False
        for sp in splits:
            sel = [r for r in rows if r["split"] == sp and pred(r)]
            any_rows |= bool(sel)
            cells.append(str(len(sel)))
            bal_cells.append(str(len(sel)))
            for m in METHODS:
                v, _ = _mean(r.get(m, {}).get(key) for r in sel)  # a baseline left out (--baselines): "-"
                b, nb = _mean(r.get(m, {}).get("balanced_accuracy") for r in sel)
                cells.append(_f(v, 3 if key == "mIoU" else 4))
                bal_cells.append("-" if nochange else _f(b))
                summary.setdefault(label, {}).setdefault(sp, {})[m] = {key: v, "balanced_accuracy": None if nochange else b, "n": len(sel), "n_balanced": nb}
        if not any_rows:
            continue
        metric = "FPR %" if nochange else "mIoU"
        lines.append(f"| {label} | {metric} | " + " | ".join(cells) + " |")
        if not nochange:
            bal_lines.append(f"| {label} | bal. acc. | " + " | ".join(bal_cells) + " |")
    per = ["", "Per pair:", "", "| split | pair | change type | nuisances | changes | PlenoCI | 2D | primitive | train s |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        key, d = ("mIoU", 3) if r["plenoci"]["kind"] == "change" else ("fpr_pct", 4)
        per.append(f"| {r['split']} | {r['pair']} | {r['change_type']} | {', '.join(r['nuisances']) or '-'} | {'; '.join(r['changes']) or '-'} | "
                   + " | ".join(f"{_f(r.get(m, {}).get(key), d)}{' (FPR %)' if key == 'fpr_pct' and m == 'plenoci' else ''}" for m in METHODS)
                   + f" | {r['train_s']} |")
    return "\n".join(lines + bal_lines + per), summary


def _variant_dir(args, kind: str) -> str:
    """Folder name under --out for this run's diffs (kind 'diff') or default report (kind 'report'): the kind, then
    '_reused' with --reuse-runs, the preset's stem and the --*-set settings, so a rescore never writes over another.
    A report of a subset of the pairs (--only, --max-pairs) also gets '_only-<8 hex digits of the subset>': two runs
    on different subsets sharing one --out (e.g. two processes, one per half of a split) write two reports, where
    before the second overwrote the first's tables (the diffs are per pair and do not collide)."""
    name = ((f"{kind}_reused" if args.reuse_runs else kind) + (f"_{args.thresholds.stem}" if args.thresholds else "")
            + "".join(f"_{k}-{v}" for k, v in {**args.plenoci_set, **args.evidence_set, **args.feature_set}.items()))
    subset = sorted(getattr(args, "only", None) or []), getattr(args, "max_pairs", None)
    if kind == "report" and (subset[0] or subset[1] is not None):
        name += "_only-" + hashlib.sha1(repr(subset).encode()).hexdigest()[:8]
    return name


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--pairs", type=Path, help="folder of scene pairs (<name>/before, <name>/after)")
    src.add_argument("--suite", type=Path, help="a suite folder written by ns-plenoci-synth --suite (validated first)")
    ap.add_argument("--split", choices=("calib", "test", "both"), default="both", help="suite mode: which split(s) to score")
    ap.add_argument("--out", type=Path, default=Path("outputs/score_pairs"))
    ap.add_argument("--report", type=Path, default=None,
                    help="folder for the markdown tables and the JSON of every score (default: <out>/report, or <out>/report_reused[_<preset>][_<settings>] as the diffs' folder is named; with --only / --max-pairs a suffix _only-<hash of the subset>)")
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--cap-max", type=int, default=50_000)
    ap.add_argument("--train-seed", type=int, default=0,
                    help="PlenociSplatModelConfig.seed of every training (initialisation, instance-loss sampling); "
                         "another seed measures the run-to-run spread of the figures at the same settings")
    ap.add_argument("--mask-mode", choices=("auto", "geometric", "hybrid", "colour"), default=None,
                    help="classical mask mode of the trainings (default: the preset's, auto = geometric with depth)")
    ap.add_argument("--mask-set", action="append", default=None, metavar="KEY=VALUE",
                    help="a mask setting of the trainings (InstanceMaskConfig field, repeatable), e.g. "
                         "hybrid_colour_delta=0.06 (bench_masks.py scores settings on a split's 2D masks)")
    ap.add_argument("--plenoci-set", action="append", metavar="KEY=VALUE",
                    help="a PlenoCI setting (PlenoCIConfig field of configs/plenoci.yaml, repeatable) replaced for "
                         "the PlenoCI diffs of this run, e.g. array_spacing=fixed --plenoci-set spacing=0.04 (settles a "
                         "preset choice on the calib split; the written reports record the PlenoCI config used)")
    ap.add_argument("--evidence-set", action="append", metavar="KEY=VALUE",
                    help="an evidence setting of the PlenoCI diffs (EvidenceConfig field, repeatable; ns-plenoci-diff "
                         "--evidence.KEY), e.g. interior_stride=4; the diffs' report.json and evidence.pt record it")
    ap.add_argument("--feature-set", action="append", metavar="KEY=VALUE",
                    help="a feature setting of the diffs (FeatureConfig field, repeatable; ns-plenoci-diff "
                         "--features.KEY), e.g. fallback_chroma_weight=3; backend stays 'fallback' unless given")
    ap.add_argument("--only", nargs="*", default=None, help="pair names to score (default: all; suite mode: names or split/name)")
    ap.add_argument("--max-pairs", type=int, default=None, help="suite mode: score at most this many pairs per split (the first ones)")
    ap.add_argument("--reuse-runs", action="store_true",
                    help="use the trainings already in --out/runs (the latest of each capture) instead of training")
    ap.add_argument("--thresholds", type=Path, default=None,
                    help="threshold preset for the PlenoCI diffs (e.g. what ns-plenoci-calibrate wrote from the calib "
                         "split; default the global configs/change.yaml)")
    ap.add_argument("--baselines", nargs="*", choices=METHODS[1:], default=list(METHODS[1:]),
                    help="baselines diffed and scored beside PlenoCI (default both; `--baselines` with none rescores "
                         "PlenoCI alone, e.g. a preset on reused runs: the baseline columns then read '-')")
    ap.add_argument("--jobs", type=int, default=1,
                    help="pairs scored at once, each in its own process (GPU machine: small captures leave the GPU "
                         "mostly idle, so 4-6 jobs share it well; on 2 CPU cores keep 1). A pair that fails is "
                         "reported with its error and the others go on")
    args = ap.parse_args(argv)
    from bench_masks import parse_set  # the same KEY=VALUE parser as the mask benchmark

    from plenoci_ns.plenoptic import default_config  # the PlenoCIConfig fields --plenoci-set may replace

    args.mask_set = {k: v for text in (args.mask_set or []) for k, v in parse_set(text).items()}
    args.plenoci_set = {k: v for text in (args.plenoci_set or []) for k, v in parse_set(text, default_config()).items()}
    from plenoci_ns.change.evidence import EvidenceConfig

    args.evidence_set = {k: v for text in (args.evidence_set or []) for k, v in parse_set(text, EvidenceConfig()).items()}
    from plenoci_ns.change.features import FeatureConfig

    args.feature_set = {k: v for text in (args.feature_set or []) for k, v in parse_set(text, FeatureConfig()).items()}
    args.features = FeatureConfig(**{"backend": "fallback", **args.feature_set})  # every diff's features
    os.environ.setdefault("TORCH_FORCE_NO_WEIGHTS_ONLY_LOAD", "1")
    if args.report is None:  # the scores are always written, not only printed
        args.report = args.out / _variant_dir(args, "report")

    if args.suite is not None:
        from plenoci_ns.data.suite import SuiteError, pair_summary, validate_suite

        splits = ["calib", "test"] if args.split == "both" else [args.split]
        try:
            suite = validate_suite(args.suite, splits)  # before any training
        except SuiteError as e:
            raise SystemExit(f"[score_pairs] {e}") from e
        todo = []
        for sp in splits:
            ps = suite.pairs(sp)
            if args.only:
                ps = [p for p in ps if p.name in args.only or f"{sp}/{p.name}" in args.only]
            if args.max_pairs is not None:
                ps = ps[: args.max_pairs]
            todo += ps
        if not todo:
            raise SystemExit(f"[score_pairs] no pair of {args.suite} ({', '.join(splits)}) matches --only/--max-pairs")
        print(f"[score_pairs] suite {args.suite} (seed {suite.manifest['seed']}) validated; scoring {len(todo)} pair(s)", flush=True)
    elif args.split != "both" or args.max_pairs is not None:
        raise SystemExit("--split and --max-pairs apply to --suite only")
    import torch

    dev = "cuda" if torch.cuda.is_available() else "cpu"
    if args.suite is not None:
        jobs = [(sp.path, sp.name, {k: v for k, v in pair_summary(sp).items() if k != "pair"}) for sp in todo]
    else:
        names = sorted(p.name for p in args.pairs.iterdir() if (p / "before").is_dir() and (p / "after").is_dir())
        if args.only:
            names = [n for n in names if n in args.only]
        if not names:
            raise SystemExit(f"no scene pairs (<name>/before and <name>/after) in {args.pairs}")
        jobs = [(args.pairs / name, name, {}) for name in names]
    rows, failed = _score_all(jobs, args, dev)
    gpu, date, cmd = stamp(argv, dev == "cuda")
    from plenoci_ns.change.features import FeatureExtractor

    feats = FeatureExtractor(args.features).name

    trained = (f"trainings reused from {args.out / 'runs'} (--steps/--cap-max not applied)" if args.reuse_runs else
               f"{args.steps} training steps per capture, cap {args.cap_max} Gaussians, training seed {args.train_seed}")
    preset = f"preset {args.thresholds}" if args.thresholds else "global preset"
    if args.plenoci_set:
        preset += f", PlenoCI settings replaced: {args.plenoci_set}"
    if args.evidence_set:
        preset += f", evidence settings: {args.evidence_set}"
    if args.feature_set:
        preset += f", feature settings: {args.feature_set}"
    head = [f"device: {gpu}; date: {date}; {trained}; {preset}; "
            f"features {feats} (no DINOv2 weights here); command: `{cmd}`", ""]
    if failed:
        head += [f"**{len(failed)} pair(s) failed and are not in the tables:** " + "; ".join(failed), ""]
    if args.suite is not None:
        table, summary = suite_tables(rows, splits)
        head[0] += f"; suite {args.suite} (seed {suite.manifest['seed']})"
        publish("\n".join(head) + table, args.report, "score_suite.md", "score_suite.json",
                {"rows": rows, "summary": summary, "suite": str(args.suite), "seed": suite.manifest["seed"], "splits": splits,
                 "steps": args.steps, "cap_max": args.cap_max, "train_seed": args.train_seed, "mask_mode": args.mask_mode, "mask_set": args.mask_set, "device": gpu, "date": date, "command": cmd,
                 "failed": failed})
        return 1 if failed else 0
    lines = head + ["| pair | PlenoCI mIoU | F1 | balanced acc. | FPR % | pairwise2d mIoU / FPR % | primitive mIoU / FPR % | diff s |",
                    "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        p, a, b = r["plenoci"], r.get("pairwise2d", {}), r.get("primitive", {})
        if p["kind"] == "change":
            lines.append(f"| {r['pair']} | {_f(p['mIoU'])} | {_f(p['F1'])} | {_f(p['balanced_accuracy'])} | - | "
                         f"{_f(a.get('mIoU'))} | {_f(b.get('mIoU'))} | {_f(p['seconds'], 1)} |")
        else:
            lines.append(f"| {r['pair']} (no change) | - | - | - | {_f(p['fpr_pct'])} | {_f(a.get('fpr_pct'))} | "
                         f"{_f(b.get('fpr_pct'))} | {_f(p['seconds'], 1)} |")
    publish("\n".join(lines), args.report, "score_pairs.md", "score_pairs.json",
            {"rows": rows, "device": gpu, "date": date, "command": cmd, "failed": failed})
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
