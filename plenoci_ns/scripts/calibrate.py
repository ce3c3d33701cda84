"""ns-plenoci-calibrate: fit the whole threshold preset on a calibration split, write it with its provenance."""

from __future__ import annotations

import dataclasses
import json
import platform
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Dict, List, Literal, Optional, Tuple

import numpy as np
import torch
import tyro
import yaml
from rich.console import Console
from rich.progress import Progress

from plenoci_ns.change.detect import load_threshold_preset, preset_plenoci_config
from plenoci_ns.change.evidence import load_evidence
from plenoci_ns.change.features import FeatureConfig
from plenoci_ns.change.gating import PRESET_PATH, Thresholds
from plenoci_ns.change.grid import CALIB_GRID, PairData, aggregate, calibrate_offline
from plenoci_ns.change.instance_check import InstanceCheckConfig, instance_stats, preset_instance_check
from plenoci_ns.change.run import (
    DiffCommandConfig,
    _run_ref,
    check_one_frame,
    eval_and_sample_cameras,
    load_model,
    run_diff,
)
from plenoci_ns.data.scene_pair import read_change_mask
from plenoci_ns.eval.metrics import _resolve_gt, read_class_prediction
from plenoci_ns.plenoptic import default_config


@dataclass
class CalibrateConfig:
    """Fit every threshold of configs/change.yaml (and PlenoCI's tau2, T, which only change the PlenoCI rays' w_geo)
    on the pairs of a calibration split ALONE, by a grid search over each pair's saved evidence.

    Each pair's evidence is gathered once (one ns-plenoci-diff per pair, which saves its ray tables as evidence.pt)
    and re-gated off-line for every setting (plenoci_ns/change/grid.py: calibrate_offline): first tau_inst, tau_anc,
    min_opacity, the score's form (score_prior, score_relative), tau_mask -- and the switches tau_snr (held off),
    tau_phi (off or 0.7), tau_shade (held at the preset's 0.6), tau_colour (held at 1.2) and trim_colour (held at 0.4) unless --grid gives them values -- for the mean binary mIoU over change pairs under a false-positive budget
    on no-change pairs, then tau2, T, tau_inst_geo, tau_geo, tau_wgeo for the mean geometric/appearance balanced
    accuracy. The switches' own constants (phi_sigmas, phi_level) are held at the preset (benchmarks/fit_gate.py
    searches any key off-line).
    Models come from --diffs (ns-plenoci-diff outputs), --runs (trained plenoci-splat runs, e.g. what
    benchmarks/score_pairs.py writes and reuses with --reuse-runs), or are trained here (--train-steps, --cap-max).
    Writes the preset YAML (load it with ns-plenoci-diff --thresholds FILE) with its provenance: split, pairs, seed,
    model settings, date, scores. Never fit on the split you report.
    """

    pairs: Tuple[Path, ...]
    """Calibration split(s): a folder of scene pairs <pairs>/<name>/{before,after}, e.g. <suite>/calib from
    ns-plenoci-synth --suite. Pairs without after/change (or with all-zero masks) are no-change pairs. Several
    folders fit one preset on all of them at once, e.g. the same calib split at two model scales (`--pairs
    suite96/calib suite128/calib --diffs d96 d128`): the fit then needs one setting that works at every scale, and
    its leave-out estimate holds a scene out of every split together (leave-one-scene-out, by pair name)."""
    output: Path = Path("outputs/calibrate/change.yaml")
    """Preset YAML to write (refused if it exists, unless --overwrite). To make it the global preset, copy it over
    configs/change.yaml after checking it."""
    runs: Tuple[Path, ...] = ()
    """Folder(s) of trained runs, one per --pairs folder in the same order: <runs>/<pair>_before/plenoci-splat/
    <timestamp>/config.yml and <pair>_after/... (the latest timestamp is used), as benchmarks/score_pairs.py --out X
    writes under X/runs."""
    diffs: Tuple[Path, ...] = ()
    """Folder(s) of ns-plenoci-diff outputs (--method plenoci, with evidence.pt), one per --pairs folder in the same
    order: <diffs>/<pair>_plenoci/ (score_pairs layout) or <diffs>/<pair>/. Takes precedence over --runs."""
    work: Path = Path("outputs/calibrate/work")
    """Where trainings and diffs made by this command go (<work>/runs, <work>/diffs; <work>/set<i>/... with several
    --pairs folders); existing diffs of the same runs are reused."""
    train_steps: int = 400
    """Training steps per capture when neither --runs nor --diffs is given (CPU: the reference renderer)."""
    cap_max: int = 3000
    """Gaussian cap (MCMC) when training here."""
    n_sample_views: int = 20
    """Sample views per diff (the paper: 20)."""
    max_fpr_pct: float = 0.05
    """False-positive budget (mean % of pixels over no-change pairs) the detection thresholds must meet."""
    grid: Annotated[Dict[str, Tuple[float, ...]], tyro.conf.UseAppendAction] = field(default_factory=dict)
    """Replace the values searched for some keys of plenoci_ns/change/grid.py CALIB_GRID, e.g.
    `--grid split_large_share 1.0` to hold a switch fixed (fewer settings: faster); repeat it for several keys
    (`--grid tau_inst 0.1 0.2 --grid tau_mask 0.5`). Recorded in the provenance. (Until 2026-12-17 a repeated
    --grid kept only its last key.)"""
    compare_rgb_error: bool = True
    """Also fit with the other delta_rgb definition (channel_mean vs the paper's l1, EvidenceConfig.rgb_error) and
    report its score (a departure check); --no-compare-rgb-error halves the time."""
    selection: Literal["best", "smoothed"] = "best"
    """How the detection setting is picked: 'best' -- the best calib mIoU within the FPR budget; 'smoothed' -- the
    best mean objective over the setting and its grid neighbours (prefers a plateau to a knife-edge optimum;
    plenoci_ns/change/grid.py SELECTIONS). 'best' was chosen by leave-one-pair-out on the seed-2026 calib split
    (0.679 vs 0.569). The provenance holds the selected row and the best in-sample row."""
    device: str = "auto"
    """'auto', 'cuda' or 'cpu' for diffs and coverage renders."""
    backend: str = "auto"
    """Renderer of the coverage renders ('auto', 'torch', 'cpu', 'cuda'; see plenoci_ns.render.render)."""
    seed: int = 0
    """Seed of the diffs (and trainings) run here; recorded in the provenance."""
    features: FeatureConfig = field(default_factory=lambda: FeatureConfig(backend="fallback"))
    """Feature backend of the diffs run here (default the weight-free fallback; no DINOv2 weights are shipped)."""
    overwrite: bool = False
    """Replace an existing --output."""


class CalibrateError(ValueError):
    """Bad input to ns-plenoci-calibrate; the message names the pair or file and the fix. Raised before work."""


def _pair_names(root: Path) -> List[str]:
    if not root.is_dir():
        raise CalibrateError(f"--pairs {root}: no such folder (a calibration split: <pairs>/<name>/before, after)")
    names = sorted(p.name for p in root.iterdir() if p.is_dir() and not p.name.startswith("."))
    if not names:
        raise CalibrateError(f"--pairs {root}: no pair folders in it")
    for n in names:
        for cap in ("before", "after"):
            if not (root / n / cap / "transforms.json").is_file():
                raise CalibrateError(f"pair {n}: {root / n / cap / 'transforms.json'} missing; every pair needs "
                                     "before/ and after/ in the scene-pair layout (shared/spec/scene-pair-format.md)")
    return names


def _latest_run(runs: Path, name: str, cap: str) -> Path:
    found = sorted((runs / f"{name}_{cap}" / "plenoci-splat").glob("*/config.yml"))
    if not found:
        raise CalibrateError(f"pair {name}: no trained run {runs / f'{name}_{cap}'}/plenoci-splat/<timestamp>/config.yml "
                             f"for its {cap} capture; train it (benchmarks/score_pairs.py --out {runs.parent}) or "
                             "leave out --runs to train here")
    return found[-1]


def _diff_dir(diffs: Path, name: str) -> Path:
    for d in (diffs / f"{name}_plenoci", diffs / name):
        if (d / "evidence.pt").is_file() and (d / "report.json").is_file():
            return d
    raise CalibrateError(f"pair {name}: no ns-plenoci-diff output with evidence.pt in {diffs / (name + '_plenoci')} "
                         f"or {diffs / name}; re-run the diff (it writes evidence.pt since 2026-12-15) or pass --runs")


def _given_diffs(diffs: Path, name: str) -> Dict[str, Path]:
    out = {"plenoci": _diff_dir(diffs, name)}
    rep = json.loads((out["plenoci"] / "report.json").read_text())
    paths = {i.get("path") for i in rep.get("instance_path") or []}
    if paths - {"instances"}:
        raise CalibrateError(f"pair {name}: {out['plenoci']} gated on {sorted(paths)}, not the trained instance ids; "
                             "re-run it with --instance-check.path instances (calibration fits the collapse check "
                             "itself), or pass --runs")
    d2 = diffs / f"{name}_pairwise2d"
    if (d2 / "report.json").is_file():
        out["pairwise2d"] = d2
    return out


def _model_settings(tcfg) -> Dict[str, Any]:
    m = tcfg.pipeline.model
    dm = tcfg.pipeline.datamanager
    return {"steps": getattr(tcfg, "max_num_iterations", None), "cap_max": getattr(m, "cap_max", None),
            "renderer": getattr(m, "renderer", None), "sh_degree": getattr(m, "sh_degree", None),
            "masks": getattr(getattr(dm, "masks", None), "source", None), "device": tcfg.machine.device_type}


def _paths(v) -> Tuple[Path, ...]:
    """A CLI or API value of --pairs / --runs / --diffs as a tuple of paths (one Path, None or a sequence)."""
    if v is None:
        return ()
    if isinstance(v, (str, Path)):
        return (Path(v),)
    return tuple(Path(x) for x in v)


@dataclass(frozen=True)
class CalibSet:
    """One calibration split of the fit: its pair folder, where its models or diffs come from, and its label (the
    prefix of its pairs' names when the fit reads several splits)."""

    pairs: Path
    runs: Optional[Path]
    diffs: Optional[Path]
    work: Path
    label: str


def calib_sets(cfg: CalibrateConfig) -> List[CalibSet]:
    """The splits of ``cfg`` (--pairs with their --runs / --diffs), checked for matching counts before any work."""
    pairs, runs, diffs = _paths(cfg.pairs), _paths(cfg.runs), _paths(cfg.diffs)
    if not pairs:
        raise CalibrateError("--pairs: give at least one calibration split folder")
    for flag, v in (("--runs", runs), ("--diffs", diffs)):
        if v and len(v) != len(pairs):
            raise CalibrateError(f"{flag}: {len(v)} folder(s) for {len(pairs)} --pairs split(s); give one per split, "
                                 "in the same order")
    if len(pairs) == 1:
        return [CalibSet(pairs[0], runs[0] if runs else None, diffs[0] if diffs else None, Path(cfg.work), "")]
    labels = [p.resolve().parent.name or f"set{i}" for i, p in enumerate(pairs)]
    if len(set(labels)) != len(labels):
        labels = [f"set{i}" for i in range(len(pairs))]
    return [CalibSet(p, runs[i] if runs else None, diffs[i] if diffs else None, Path(cfg.work) / f"set{i}", labels[i])
            for i, p in enumerate(pairs)]


def prepare(cfg: CalibrateConfig, cs: CalibSet, names: List[str], log=print) -> Dict[str, Dict[str, Path]]:
    """Per pair of split ``cs``, the ns-plenoci-diff outputs calibration reads: ``plenoci`` (gated on the trained
    instance ids, with evidence.pt) and, when available, ``pairwise2d`` (the collapse fallback's masks): given
    (--diffs), made from given runs, or trained and made here (under ``cs.work``)."""
    if cs.diffs is not None:
        return {n: _given_diffs(cs.diffs, n) for n in names}
    runs: Dict[str, Dict[str, Path]] = {}
    if cs.runs is not None:
        runs = {n: {c: _latest_run(cs.runs, n, c) for c in ("before", "after")} for n in names}  # all checked first
    else:
        from plenoci_ns.splat.config import tiny_trainer_config, train  # deferred: nerfstudio, only to train here

        dev = "cuda" if (cfg.device in ("auto", "cuda") and torch.cuda.is_available()) else "cpu"
        for n in names:
            runs[n] = {}
            for c in ("before", "after"):
                try:
                    runs[n][c] = _latest_run(cs.work / "runs", n, c)
                    log(f"calibrate: reusing {runs[n][c]}")
                    continue
                except CalibrateError:
                    pass
                tc = tiny_trainer_config(cs.pairs / n / c, cs.work / "runs", cfg.train_steps, device=dev,
                                         renderer="auto")
                tc.pipeline.model.cap_max = cfg.cap_max
                tc.experiment_name = f"{n}_{c}"
                tc.machine.seed = cfg.seed
                log(f"calibrate: training {n}/{c} ({cfg.train_steps} steps, cap {cfg.cap_max}, {dev})")
                runs[n][c] = train(tc)
    out = {}
    for n in names:
        out[n] = {}
        for method in ("plenoci", "pairwise2d"):
            d = cs.work / "diffs" / f"{n}_{method}"
            if (d / "report.json").is_file() and (method != "plenoci" or (d / "evidence.pt").is_file()):
                rep = json.loads((d / "report.json").read_text())
                paths = {i.get("path") for i in rep.get("instance_path") or []}
                if rep.get("before") == str(runs[n]["before"]) and rep.get("after") == str(runs[n]["after"]) and \
                        (method != "plenoci" or paths == {"instances"}):
                    log(f"calibrate: reusing the diff {d}")
                    out[n][method] = d
                    continue
            log(f"calibrate: {'gathering evidence' if method == 'plenoci' else 'the 2D fallback'} for {n} "
                f"(ns-plenoci-diff --method {method} -> {d})")
            # evidence on the trained instance ids always (path=instances): the collapse check is fitted off-line
            run_diff(DiffCommandConfig(before=runs[n]["before"], after=runs[n]["after"], output=d, overwrite=True,
                                       n_sample_views=cfg.n_sample_views, device=cfg.device, seed=cfg.seed,
                                       features=cfg.features, method=method,
                                       instance_check=InstanceCheckConfig(path="instances")), log=log)
            out[n][method] = d
    return out


def load_pair(name: str, pair_dir: Path, diff_dirs: Dict[str, Path], device: str, backend: str = "auto",
              grouping=None):
    """A grid.PairData from one pair's diff outputs and its ground truth; also the model settings and the diff report."""
    diff_dir = diff_dirs["plenoci"]
    rep = json.loads((diff_dir / "report.json").read_text())
    if rep.get("method") != "plenoci":
        raise CalibrateError(f"pair {name}: {diff_dir} is a --method {rep.get('method')} output; calibrate needs plenoci")
    saved = load_evidence(diff_dir / "evidence.pt")
    m0, m1 = load_model(_run_ref(Path(rep["before"]), "before")), load_model(_run_ref(Path(rep["after"]), "after"))
    record = check_one_frame(m0, m1)
    dev = torch.device("cuda" if (device == "auto" and torch.cuda.is_available()) else
                       ("cpu" if device == "auto" else device))
    eval_cams = eval_and_sample_cameras(m1, 1).eval_cams
    src = _resolve_gt(pair_dir)
    gt = {s: (read_change_mask(p) if p is not None else np.zeros(src.size_of[s], np.uint8)) for s, p in src.paths.items()}
    missing = [s for s in gt if s not in eval_cams]
    if missing:
        raise CalibrateError(f"pair {name}: ground-truth views {missing[:5]} are not test views of {m1.config_path}")
    masks_2d = None
    if "pairwise2d" in diff_dirs:
        cdir = diff_dirs["pairwise2d"] / "masks" / "classes"
        masks_2d = {s: read_class_prediction(cdir / f"{s}.png") for s in gt if (cdir / f"{s}.png").is_file()}
    # the share the diff's collapse check reads: the trained ids, Gaussians of opacity >= its min_opacity
    shares = [instance_stats(m.gaussians.instance_ids, m.gaussians.opacity())["largest_share"] for m in (m0, m1)]
    # the ids the diff gated on (the trained instance ids: prepare runs it with path=instances)
    g0, g1 = (dataclasses.replace(m.gaussians, instance_ids=saved.instance_ids[t]).to(dev) for t, m in enumerate((m0, m1)))
    pd = PairData(name, g0, g1, saved, {k: c.to(device=dev) for k, c in eval_cams.items()}, gt, backend,
                  record=record, grouping=grouping, masks_2d=masks_2d, largest_share=shares)
    return pd, {"before": _model_settings(m0.trainer_config), "after": _model_settings(m1.trainer_config),
                "resolution": rep.get("resolution"), "n_gaussians": rep.get("n_gaussians"),
                "largest_share": [round(x, 4) for x in shares]}, rep


def _best_by(rows, key: str, max_fpr_pct: float) -> Dict[str, Any]:
    """Best mean mIoU over detection rows within the FPR budget, per value of ``key``."""
    out: Dict[str, Any] = {}
    for r in rows:
        if (r["fpr_pct"] or 0.0) > max_fpr_pct or r["miou"] is None:
            continue
        k = str(r[key])
        out[k] = max(out.get(k, 0.0), round(float(r["miou"]), 4))
    return out


def _fmt(x):
    return None if x is None else round(float(x), 4)


def _row(r: Dict[str, Any]) -> Dict[str, Any]:
    """A grid row for the provenance: floats rounded, the rest as they are."""
    return {k: (_fmt(v) if isinstance(v, float) else v) for k, v in r.items()}


def main(cfg: CalibrateConfig, log=print) -> Path:
    t0 = time.time()
    out = Path(cfg.output)
    if out.exists() and not cfg.overwrite:
        raise CalibrateError(f"{out} exists: pass --overwrite to replace it (nothing was done)")
    unknown = sorted(set(cfg.grid) - set(CALIB_GRID))
    if unknown or any(len(v) == 0 for v in cfg.grid.values()):
        raise CalibrateError(f"--grid: unknown key(s) {unknown} or empty value lists; keys: {sorted(CALIB_GRID)}")
    grid = {**CALIB_GRID, **{k: [float(x) for x in v] for k, v in cfg.grid.items()}}
    sets = calib_sets(cfg)
    set_names = [_pair_names(Path(cs.pairs)) for cs in sets]  # every split checked before any work
    set_diffs = [prepare(cfg, cs, nm, log) for cs, nm in zip(sets, set_names)]
    data, settings, reports, names, scenes = [], {}, {}, [], []
    for cs, nm, diffs in zip(sets, set_names, set_diffs):
        for n in nm:
            key = f"{cs.label}/{n}" if cs.label else n
            pd, st, rep = load_pair(key, Path(cs.pairs) / n, diffs[n], cfg.device, cfg.backend)
            if pd.masks_2d is None:
                log(f"calibrate: {key}: no pairwise2d diff beside {diffs[n]['plenoci']}: this pair always takes the "
                    "instance path in the fit (its collapse fallback cannot be scored)")
            data.append(pd)
            names.append(key)
            scenes.append(n)
            settings[key] = st
            reports[key] = rep
            log(f"calibrate: {key}: {pd.kind} pair, {len(pd.stems)} evaluation views, Gaussians {st['n_gaussians']}, "
                f"largest instance {st['largest_share']}")
    if not any(p.kind == "change" for p in data):
        raise CalibrateError(f"--pairs {' '.join(str(cs.pairs) for cs in sets)}: no pair has changed ground-truth "
                             "pixels; nothing to fit on")
    # one preset is fitted for one way of gathering evidence: refuse pairs gathered differently (rgb_error excepted:
    # it is applied at pooling and compared below)
    ecfgs = [dataclasses.replace(p.saved.evidence_config, rgb_error="channel_mean") for p in data]
    odd = [p.name for p, e in zip(data, ecfgs) if e != ecfgs[0]]
    if odd:
        raise CalibrateError(f"pairs {odd[:5]} were gathered with other evidence settings than pair {data[0].name} "
                             f"({dataclasses.asdict(ecfgs[0])}); re-run their diffs with the same settings")
    base = Thresholds()
    pc = default_config()
    ecfg_name = data[0].saved.evidence_config.rgb_error
    results = {}
    with Progress() as prog:
        tasks: Dict[str, Any] = {}

        other = "l1" if ecfg_name == "channel_mean" else "channel_mean"
        for rgb_error in (ecfg_name, other) if cfg.compare_rgb_error else (ecfg_name,):
            def progress(stage, i, k, rgb_error=rgb_error):
                key = f"{rgb_error}: {stage}"
                if key not in tasks:
                    tasks[key] = prog.add_task(key, total=k)
                prog.update(tasks[key], completed=i)
                if not prog.console.is_terminal and (i == k or i % max(1, k // 10) == 0):  # logs, CI: no live bar
                    log(f"calibrate: {key} {i}/{k} settings, {time.time() - t0:.0f} s")

            results[rgb_error] = calibrate_offline(data, base, pc.tau2, pc.temperature, rgb_error, grid=grid,
                                                   max_fpr_pct=cfg.max_fpr_pct, progress=progress,
                                                   selection=cfg.selection, groups=scenes)
    best = results[ecfg_name]
    # the global preset scored the same way, for comparison
    global_ic = preset_instance_check()
    global_scores = {p.name: p.evaluate(base, pc.tau2, pc.temperature, ecfg_name, global_ic["max_largest_share"],
                                        global_ic["split_large_share"]) for p in data}
    th: Thresholds = best["thresholds"]
    prov = {
        "fitted_by": "ns-plenoci-calibrate (grid search over each pair's saved evidence, plenoci_ns/change/grid.py)",
        "command": " ".join(["ns-plenoci-calibrate"] + sys.argv[1:]) if sys.argv and "calibrate" in sys.argv[0] else None,
        "split": str(Path(sets[0].pairs).resolve()) if len(sets) == 1 else [str(Path(cs.pairs).resolve()) for cs in sets],
        "pairs": names, "seed": cfg.seed,
        "model_settings": {n: settings[n] for n in names},
        "features": sorted({str((r.get("feature_backend") or {}).get("name")) for r in reports.values()}),
        "evidence": {**dataclasses.asdict(data[0].saved.evidence_config), "rgb_error": ecfg_name},
        "date": time.strftime("%Y-%m-%d %H:%M:%S"), "host": platform.node(),
        "objective": f"detection: max mean binary mIoU over change pairs s.t. mean no-change FPR <= {cfg.max_fpr_pct} %"
                     f" (selection '{cfg.selection}'); classification: max mean balanced accuracy",
        "grid": {k: list(v) for k, v in grid.items()},
        "selection": {"rule": cfg.selection, "selected_detection_row": _row(best["selected_detection_row"]),
                      "best_in_sample_detection_row": _row(best["best_in_sample"])},
        "score": {k: _fmt(v) if isinstance(v, float) else v for k, v in best["score"].items()},
        "score_per_pair": {n: {k: (_fmt(v) if isinstance(v, float) else v) for k, v in s.items()}
                           for n, s in best["per_pair"].items()},
        "leave_one_pair_out": {"note": "each calib pair scored with the detection thresholds fitted on the other "
                                        "pairs: an estimate, from the calib split alone, of the score on pairs the fit "
                                        "has not seen; the gap to score.miou is the overfit" +
                                        ("" if len(sets) == 1 else "; with several splits a scene (pair name) is held "
                                         "out of every split together (leave-one-scene-out)"),
                               "miou": _fmt(best["leave_one_out"]["miou"]), "fpr_pct": _fmt(best["leave_one_out"]["fpr_pct"]),
                               "per_pair": {n: {"miou": _fmt(v["miou"]), "fpr_pct": _fmt(v["fpr_pct"])}
                                            for n, v in best["leave_one_out"]["per_pair"].items()}},
        "classification_leave_out": {
            "note": "each pair's geo/app balanced accuracy under the classification setting fitted on the other "
                    "pairs (scenes, with several splits); an approximation (grid.classification_leave_one_out)",
            "balanced_accuracy": _fmt(best["classification_leave_one_out"]["balanced_accuracy"])},
        "global_preset_score": {k: _fmt(v) if isinstance(v, float) else v
                                for k, v in aggregate(list(global_scores.values())).items()},
        "departures": {
            "rgb_error": {e: {k: _fmt(v) if isinstance(v, float) else v for k, v in r["score"].items()}
                          for e, r in results.items()},
            "best_balanced_accuracy_with_tau_wgeo_0 (paper's rule)": _fmt(best["best_balanced_accuracy_with_tau_wgeo_0"]),
            "best_balanced_accuracy_with_tau_anc_geo = tau_anc (paper's rule)":
                _fmt(best["best_balanced_accuracy_with_tau_anc_geo_eq_tau_anc"]),
            # ours, switchable: the best calib mIoU (within the FPR budget) with each value held fixed
            "split_large_share (1.0 = off, the paper)": _best_by(best["rows_detection"], "split_large_share", cfg.max_fpr_pct),
            "max_largest_share (1.0 = never the 2D fallback)": _best_by(best["rows_detection"], "max_largest_share",
                                                                         cfg.max_fpr_pct),
        },
        "seconds": round(time.time() - t0, 1),
    }
    doc = {"thresholds": {k: float(v) for k, v in th.to_dict().items()},
           "instance_check": {"max_largest_share": float(best["max_largest_share"] if best["max_largest_share"]
                                                         is not None else global_ic["max_largest_share"]),
                              "split_large_share": float(best["split_large_share"])},
           "plenoci": {"tau2": float(best["tau2"]), "temperature": float(best["temperature"])},
           "provenance": prov}
    header = (f"# Threshold preset fitted by ns-plenoci-calibrate on {' '.join(str(cs.pairs) for cs in sets)} "
              f"({len(names)} pairs) -- see provenance.\n"
              f"# Layout of {PRESET_PATH.name}; use with ns-plenoci-diff --thresholds {out}. The plenoci: values override\n"
              "# configs/plenoci.yaml's tau2 and temperature for this preset's diffs.\n")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp")
    tmp.write_text(header + yaml.safe_dump(doc, sort_keys=False, width=110))
    # it must load as a preset (thresholds and PlenoCI overrides) before it replaces anything
    load_threshold_preset(tmp)
    preset_plenoci_config(tmp, pc)
    preset_instance_check(tmp)
    tmp.replace(out)
    rows = out.with_suffix(".grid.json")
    rows.write_text(json.dumps({e: {"detection": r["rows_detection"], "classification": r["rows_classification"],
                                    "geometric_occupancy": r["rows_geometric_occupancy"]}
                                for e, r in results.items()}, default=str))
    s = best["score"]
    log(f"calibrate: wrote {out} (grid rows: {rows}); calib mIoU {s['miou']}, balanced accuracy "
        f"{s['balanced_accuracy']}, no-change FPR {s['fpr_pct']} %; leave-one-pair-out mIoU "
        f"{prov['leave_one_pair_out']['miou']} (FPR {prov['leave_one_pair_out']['fpr_pct']} %); global preset: "
        f"{prov['global_preset_score']}")
    return out


def entrypoint() -> None:
    cfg = tyro.cli(CalibrateConfig)
    if hasattr(sys.stdout, "reconfigure"):
        sys.stdout.reconfigure(line_buffering=True)  # progress lines reach a log file as they are written
    try:
        main(cfg)
    except CalibrateError as e:
        Console(stderr=True).print(f"[red]error:[/red] {e}", markup=True, highlight=False, soft_wrap=True)
        raise SystemExit(1) from e


if __name__ == "__main__":
    entrypoint()
