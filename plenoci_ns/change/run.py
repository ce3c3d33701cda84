"""``ns-plenoci-diff``: validate two plenoci-splat runs, diff them, write every output atomically.

:func:`run_diff` is three steps a reader can follow:

1. :func:`validate` -- everything that can be checked without loading a checkpoint (output folder, options,
   thresholds file, the two runs' config.yml, which capture each was trained on, identical checkpoints), so a
   mistake costs seconds, not a full run;
2. :func:`load_inputs` + :func:`compute` -- load and check the checkpoints (one world frame), pick the views, run
   the method, group instance decisions into physical changes (:mod:`plenoci_ns.change.changes`);
3. :func:`write` -- all outputs into a temporary folder that is renamed into place only when complete.

Outputs in ``<output>/`` (paths in report.json are absolute):
  masks/binary|geometric|appearance/<stem>.png (0/255, PASLCD convention), masks/classes/<stem>.png (0/1/2),
  overlays/<stem>.png (the after photo at the capture's resolution, class hatching/outlines, change ids, legend),
  changes.json (one entry per physical change, world frame), changed_gaussians.ply (with change_class, model,
  change_id), change_channels.pt (per-Gaussian channels of both models, for ns-plenoci-view), evidence.pt (the
  per-view ray tables the evidence was pooled from and the ids gated on, for ns-plenoci-eval --diagnose and
  ns-plenoci-calibrate; plenoci method only), report.json, report.md
"""

from __future__ import annotations

import dataclasses
import difflib
import hashlib
import json
import platform
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

import cv2
import numpy as np
import torch
import yaml
from rich.progress import Progress

from ..data.scene_pair import AtomicOutputDir
from ..devices import resolve_device
from ..plenoptic import PlenoCIConfig, default_config
from ..render import Camera, Gaussians, render
from ..render._build import build_failures
from ..render.api import backends_used
from ..render.gaussians import CheckpointError, load_checkpoint_dict, resolve_checkpoint
from ..splat.runs import RunConfigError, capture_of, load_run_config
from .baselines import BaselineConfig, pairwise_2d, primitive_space
from .changes import GroupingConfig, ModelGeometry, box_of, to_world
from .detect import DEFAULT_THRESHOLDS_PATH, DiffResult, diff_models, decide, farthest_point_sampling, \
    load_threshold_preset, preset_plenoci_config, preset_provenance
from .evidence import EvidenceConfig, save_evidence
from .features import FeatureConfig, FeatureExtractor
from .gating import FIT_MIN_ANCHOR_FRACTION, Thresholds, indicators
from .grid import grid_search
from .instance_check import InstanceCheckConfig, gating_ids, preset_instance_check, use_pairwise2d
from .instance_check import resolved as resolved_check
from .masks import render_change_masks, render_change_ids
from .overlay import enlargement, overlay


class DiffInputError(ValueError):
    """Bad input to ns-plenoci-diff; the message names the file and the fix. Raised before any work."""


@dataclass
class DiffCommandConfig:
    """Find and classify changes between two plenoci-splat checkpoints of one scene pair (PlenoCI, sec. 4)."""

    before: Path
    """config.yml (or run folder) of the model trained on the pair's before/ capture."""
    after: Path
    """config.yml (or run folder) of the model trained on the pair's after/ capture."""
    output: Path
    """Folder to write; refused if it exists unless --overwrite (results land only when complete)."""
    overwrite: bool = False
    """Replace an existing output folder (only after the new results are complete)."""
    allow_swapped: bool = False
    """Accept runs whose captures are not named as the scene-pair layout names them (the --before run trained on a
    folder called 'after', or the --after run on one called 'before'); without it such runs are refused as swapped."""
    n_sample_views: int = 20
    """After-capture training views chosen by farthest point sampling for the evidence (the paper: 20)."""
    thresholds: Path = DEFAULT_THRESHOLDS_PATH
    """Threshold preset (YAML with a `thresholds:` section; keys you leave out keep the global preset's values).
    The default is the global preset used on every scene."""
    device: str = "auto"
    """'auto' (cuda when available), 'cuda' or 'cpu'."""
    seed: int = 0
    """Seed for everything random (determinism: same inputs and seed, same masks)."""
    grid_search: bool = False
    """Select tau_inst, tau_anc, tau_inst_geo on THIS scene against --gt (the paper's per-scene grid search); the
    report then says the thresholds were tuned on the scene. Default: the global preset."""
    gt: Optional[Path] = None
    """Ground-truth change masks for --grid-search: <pair>/after/change."""
    method: str = "plenoci"
    """'plenoci' (the paper's pipeline), or a baseline in the same harness: 'pairwise2d' (per-pixel eq. 10 on the two
    renders of each evaluation view) or 'primitive' (nearest-primitive matching by position and colour)."""
    grouping: GroupingConfig = field(default_factory=GroupingConfig)
    """How changed instances become physical changes in changes.json (fragment size, moves, same place)."""
    baseline: BaselineConfig = field(default_factory=BaselineConfig)
    """Baseline thresholds (used by --method pairwise2d / primitive only)."""
    features: FeatureConfig = field(default_factory=FeatureConfig)
    """Per-ray feature backend (DINOv2 or the named fallback)."""
    evidence: EvidenceConfig = field(default_factory=EvidenceConfig)
    """Edge-ray and PlenoCI-ray evidence settings."""
    plenoci: PlenoCIConfig = field(default_factory=default_config)
    """PlenoCI settings of the diff (default: the preset configs/plenoci.yaml); a --thresholds preset that carries a
    plenoci: section (what ns-plenoci-calibrate writes) replaces tau2 and temperature of these."""
    instance_check: InstanceCheckConfig = field(default_factory=InstanceCheckConfig)
    """When the gating uses the instance ids (the paper) and when spatial superpoints (collapsed ids; ours)."""


METHODS = ("plenoci", "pairwise2d", "primitive")


# ---------------------------------------------------------------------------------------------------- 1. validate


@dataclass
class RunRef:
    """One run as named on the command line, read from its config.yml only (no checkpoint loaded)."""

    name: str  # "before" / "after"
    config_path: Path
    trainer_config: Any
    ckpt_path: Path
    capture: Optional[Path]


@dataclass
class Plan:
    """What :func:`validate` established; everything after it may take minutes."""

    out_dir: Path
    thresholds: Thresholds
    thresholds_source: str
    device: torch.device
    before: RunRef
    after: RunRef


def read_thresholds(path: Path) -> Tuple[Thresholds, str]:
    """A threshold preset file, strictly: it must exist, parse as YAML and have a ``thresholds:`` mapping whose keys
    are all known (at least one). Returns the thresholds (keys left out keep the global preset's values) and the
    source to report."""
    path = Path(path)
    default = DEFAULT_THRESHOLDS_PATH
    fix = f"see {default} for the format"
    if not path.exists():
        raise DiffInputError(f"--thresholds {path}: no such file. Pass a YAML file with a `thresholds:` section "
                             f"({fix}), or leave --thresholds out for the global preset.")
    if path.is_dir():
        raise DiffInputError(f"--thresholds {path} is a folder; pass the YAML file itself ({fix}).")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        where = getattr(e, "problem_mark", None)
        at = f" at line {where.line + 1}, column {where.column + 1}" if where is not None else ""
        raise DiffInputError(f"--thresholds {path}: not valid YAML{at} ({getattr(e, 'problem', None) or e}); fix "
                             f"the file ({fix}).") from e
    except (OSError, UnicodeDecodeError) as e:
        raise DiffInputError(f"--thresholds {path}: cannot be read ({e}).") from e
    known = sorted(Thresholds.__dataclass_fields__)
    if not isinstance(data, dict) or "thresholds" not in data:
        top = sorted(data) if isinstance(data, dict) else []
        if set(top) & set(known):
            raise DiffInputError(f"--thresholds {path}: keys {sorted(set(top) & set(known))} are at the top level; "
                                 f"put them under a `thresholds:` section ({fix}).")
        raise DiffInputError(f"--thresholds {path}: no `thresholds:` section (top-level keys: {top or 'none'}); "
                             f"nothing in it would be used ({fix}).")
    th = data["thresholds"]
    if not isinstance(th, dict) or not th:
        raise DiffInputError(f"--thresholds {path}: `thresholds:` is empty or not a mapping; give at least one of "
                             f"{known} ({fix}).")
    unknown = sorted(set(th) - set(known))
    if unknown:
        hints = [f"{k} (did you mean {m[0]}?)" if (m := difflib.get_close_matches(str(k), known, 1)) else str(k)
                 for k in unknown]
        raise DiffInputError(f"--thresholds {path}: unknown key(s) {', '.join(hints)}; valid keys: {known}.")
    for k, v in th.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise DiffInputError(f"--thresholds {path}: thresholds.{k} = {v!r} is not a number.")
    if "instance_check" in data:
        try:
            preset_instance_check(path)
        except ValueError as e:
            raise DiffInputError(f"--thresholds {e} ({fix}).") from e
    if path.resolve() == default.resolve():
        return load_threshold_preset(default), "global preset"
    base = load_threshold_preset(default)
    return dataclasses.replace(base, **{k: float(v) for k, v in th.items()}), \
        f"user file {path.resolve()} (keys {sorted(th)}; the others from the global preset)"


def _device(name: str) -> torch.device:
    try:
        return resolve_device(name)
    except ValueError as e:
        raise DiffInputError(f"--device: {e}") from e


def _run_ref(path: Path, name: str) -> RunRef:
    try:
        cfg_path, tcfg = load_run_config(Path(path))
    except RunConfigError as e:
        raise DiffInputError(f"--{name} {e}") from e
    method = getattr(tcfg, "method_name", None)
    if method != "plenoci-splat":
        raise DiffInputError(f"--{name} {cfg_path}: trained by method '{method}', not plenoci-splat. ns-plenoci-diff "
                             "needs instance ids and a world-frame record: retrain with "
                             "`ns-train plenoci-splat --data ...`.")
    try:
        ckpt = resolve_checkpoint(cfg_path.parent).resolve()
    except CheckpointError as e:
        raise DiffInputError(f"--{name} {e}") from e
    return RunRef(name, cfg_path, tcfg, ckpt, capture_of(tcfg, cfg_path.parent))


def _sha1(path: Path) -> str:
    h = hashlib.sha1()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 22), b""):
            h.update(chunk)
    return h.hexdigest()


def check_distinct(b: RunRef, a: RunRef) -> None:
    """Refuse the same checkpoint (or a byte-identical copy) as --before and --after."""
    if b.ckpt_path == a.ckpt_path:
        raise DiffInputError(f"--before and --after are the same checkpoint ({b.ckpt_path}): the diff of a model with "
                             "itself is empty. Pass the run trained on the after capture as --after.")
    if b.ckpt_path.stat().st_size == a.ckpt_path.stat().st_size and _sha1(b.ckpt_path) == _sha1(a.ckpt_path):
        raise DiffInputError(f"--before {b.ckpt_path} and --after {a.ckpt_path} are byte-identical copies of one "
                             "checkpoint: the diff would be empty. Pass the run trained on the after capture as --after.")


def check_order(b: RunRef, a: RunRef, allow_swapped: bool) -> None:
    """Refuse runs whose recorded captures say they are swapped (scene-pair layout: <pair>/before, <pair>/after)."""
    if allow_swapped:
        return
    nb = b.capture.name if b.capture is not None else None
    na = a.capture.name if a.capture is not None else None
    if nb == "after" or na == "before":
        what = "swapped" if (nb == "after" and na == "before") else "in the wrong role"
        raise DiffInputError(f"captures {what}: --before {b.config_path} was trained on {b.capture} and --after "
                             f"{a.config_path} on {a.capture}. Exchange --before and --after (or pass --allow-swapped "
                             "if your captures are not named as the scene-pair layout names them).")


def validate(cfg: DiffCommandConfig) -> Plan:
    """Every check that needs no checkpoint loaded (seconds); raises :class:`DiffInputError` naming file and fix."""
    out_dir = Path(cfg.output).resolve()
    if out_dir.exists() and not cfg.overwrite:
        raise DiffInputError(f"{out_dir} exists: pass --overwrite to replace it (nothing was written).")
    if cfg.method not in METHODS:
        raise DiffInputError(f"--method must be plenoci, pairwise2d or primitive, got {cfg.method!r}")
    if cfg.grid_search and (cfg.gt is None or not Path(cfg.gt).is_dir()):
        raise DiffInputError(f"--grid-search needs --gt <pair>/after/change (got {cfg.gt}): the folder of ground-truth "
                             "masks to tune against.")
    if cfg.n_sample_views < 1:
        raise DiffInputError(f"--n-sample-views must be at least 1, got {cfg.n_sample_views}")
    th, th_source = read_thresholds(Path(cfg.thresholds))
    dev = _device(cfg.device)
    b, a = _run_ref(cfg.before, "before"), _run_ref(cfg.after, "after")
    check_distinct(b, a)
    check_order(b, a, cfg.allow_swapped)
    return Plan(out_dir, th, th_source, dev, b, a)


# ---------------------------------------------------------------------------------------------------- 2. load


@dataclass
class LoadedModel:
    name: str  # "before" / "after"
    config_path: Path
    ckpt_path: Path
    gaussians: Gaussians
    meta: Dict[str, Any]
    trainer_config: Any


def open_run(path: Path, name: str = "model") -> LoadedModel:
    """Validate and load one trained plenoci-splat run (its config.yml or folder), as ns-plenoci-diff does."""
    return load_model(_run_ref(Path(path), name))


def load_model(ref: RunRef) -> LoadedModel:
    """Load and validate one checkpoint (plenoci-splat metadata, instance ids)."""
    try:
        ckpt = load_checkpoint_dict(ref.ckpt_path)
        meta = ckpt.get("plenoci")
        if not isinstance(meta, dict) or meta.get("method") != "plenoci-splat":
            raise DiffInputError(f"{ref.ckpt_path}: no plenoci-splat metadata (ckpt['plenoci']). It was not written by "
                                 "plenoci-splat's trainer: retrain with `ns-train plenoci-splat`.")
        del ckpt
        g = Gaussians.from_nerfstudio_checkpoint(ref.ckpt_path)
    except CheckpointError as e:
        raise DiffInputError(str(e)) from e
    if g.instance_ids is None:
        raise DiffInputError(f"{ref.ckpt_path}: no instance ids (_model.instance_ids). Train to the end with "
                             "plenoci-splat (ids are clustered at every checkpoint) or resume it for one step.")
    return LoadedModel(ref.name, ref.config_path, ref.ckpt_path, g, meta, ref.trainer_config)


def check_one_frame(m0: LoadedModel, m1: LoadedModel) -> Dict[str, Any]:
    """Refuse models that are not in one world frame (what training recorded); return the shared record."""
    recs = []
    for m in (m0, m1):
        rec = m.meta.get("world_frame")
        if not isinstance(rec, dict):
            raise DiffInputError(f"{m.ckpt_path}: no world-frame record in ckpt['plenoci']['world_frame']; retrain "
                                 "with the plenoci scene-pair dataparser (`--data <pair>/{before,after}`).")
        if not rec.get("one_frame", False):
            raise DiffInputError(f"{m.ckpt_path}: trained with world_frame='{rec.get('world_frame')}' (normalised on "
                                 "its own): not in the pair's shared frame. Retrain both captures with the default "
                                 "world_frame=pair (or data).")
        recs.append(rec)
    a, b = recs
    if a.get("world_frame") != b.get("world_frame"):
        raise DiffInputError(f"{m0.ckpt_path} uses world_frame={a.get('world_frame')}, {m1.ckpt_path} uses "
                             f"{b.get('world_frame')}: retrain one of them so that both use the same.")
    Ta, Tb = np.asarray(a.get("transform")), np.asarray(b.get("transform"))
    if Ta.shape != Tb.shape or not np.allclose(Ta, Tb, atol=1e-5) or not np.isclose(a.get("scale", 0), b.get("scale", 1),
                                                                                   rtol=1e-5):
        raise DiffInputError(f"{m0.ckpt_path} and {m1.ckpt_path} were normalised differently (transform/scale differ): "
                             "they are not in one frame. Train both captures of the pair with world_frame=pair, "
                             "which normalises both with the before capture's poses.")
    if a.get("reference_sha1") != b.get("reference_sha1"):
        raise DiffInputError(f"{m0.ckpt_path} and {m1.ckpt_path} were normalised from different reference captures "
                             f"({a.get('reference')} vs {b.get('reference')}): retrain one of them.")
    return a


@dataclass
class Views:
    eval_cams: Dict[str, Camera]  # stem -> camera (model frame)
    eval_images: Dict[str, Path]  # stem -> the after capture's photo
    sample_cams: List[Camera]
    sample_names: List[str]
    train_cams: Optional[Tuple[List[Camera], List[Camera]]] = None
    """Both captures' training views (before, after), in the model frame, when the before run was given:
    EvidenceConfig.min_other_views."""


def run_dataparser_outputs(trainer_config, splits: Sequence[str], source: Any = "the run") -> Dict[str, Any]:
    """A trained run's own dataparser outputs (so the same normalisation is applied) for ``splits``, from its
    ``trainer_config``; ``source`` (its config.yml) names it in the errors. Used by the diff and by
    `plenoci_ns.eval.instances`."""
    dm_cfg = trainer_config.pipeline.datamanager
    dp_cfg = dm_cfg.dataparser
    if getattr(dm_cfg, "data", None) is not None:  # nerfstudio's datamanager hands its data to the dataparser
        dp_cfg.data = dm_cfg.data
    data = getattr(dp_cfg, "data", None)
    if data is not None and not Path(data).exists():
        raise DiffInputError(f"{source}: its capture {data} does not exist (also looked for it relative to "
                             "the folder training ran in and at the path training recorded); fix `data:` in "
                             "config.yml.")
    dp = dp_cfg.setup()
    outs = {}
    for split in splits:
        try:
            outs[split] = dp.get_dataparser_outputs(split=split)
        except Exception as e:  # noqa: BLE001 - any reader error is an input error naming the capture
            raise DiffInputError(f"{source}: cannot read the {split} views of {data} "
                                 f"({type(e).__name__}: {e}).") from e
    return outs


def _dataparser_outputs(m: LoadedModel, splits: Sequence[str]) -> Dict[str, Any]:
    return run_dataparser_outputs(m.trainer_config, splits, m.config_path)


def train_cameras(m: LoadedModel) -> List[Camera]:
    """The run's training views, in the model frame (its own dataparser)."""
    train = _dataparser_outputs(m, ("train",))["train"]
    return [Camera.from_nerfstudio(train.cameras, i) for i in range(len(train.image_filenames))]


def eval_and_sample_cameras(after: LoadedModel, n_sample: int, before: Optional[LoadedModel] = None) -> Views:
    """Evaluation views (the after capture's test split) and FPS-chosen sample views (its train split), in the
    model frame, from the after model's own dataparser (so the same normalisation is applied); with ``before``
    also both captures' training views (``Views.train_cams``)."""
    outs = _dataparser_outputs(after, ("train", "test"))
    data = getattr(after.trainer_config.pipeline.datamanager.dataparser, "data", None)
    test = outs["test"]
    if len(test.image_filenames) == 0:
        raise DiffInputError(f"{data}: the after capture has no evaluation (test) views.")
    eval_cams = {Path(f).stem: Camera.from_nerfstudio(test.cameras, i) for i, f in enumerate(test.image_filenames)}
    eval_images = {Path(f).stem: Path(f).resolve() for f in test.image_filenames}
    train = outs["train"]
    centres = train.cameras.camera_to_worlds[:, :3, 3]
    idx = farthest_point_sampling(centres, n_sample)
    after_train = [Camera.from_nerfstudio(train.cameras, i) for i in range(len(train.image_filenames))]
    return Views(eval_cams, eval_images, [after_train[i] for i in idx],
                 [Path(train.image_filenames[i]).stem for i in idx],
                 None if before is None else (train_cameras(before), after_train))


@dataclass
class Inputs:
    m0: LoadedModel
    m1: LoadedModel
    frame: Dict[str, Any]
    views: Views
    seconds: float


def load_inputs(plan: Plan, n_sample_views: int) -> Inputs:
    t = time.time()
    m0, m1 = load_model(plan.before), load_model(plan.after)
    frame = check_one_frame(m0, m1)
    views = eval_and_sample_cameras(m1, n_sample_views, before=m0)
    return Inputs(m0, m1, frame, views, time.time() - t)


# ---------------------------------------------------------------------------------------------------- 2. compute


@dataclass
class Computed:
    res: DiffResult
    g0: Gaussians
    g1: Gaussians
    extractor: FeatureExtractor
    pcfg: PlenoCIConfig
    thresholds: Thresholds
    thresholds_source: str
    grid_rows: Optional[List[Dict[str, Any]]]
    changes: List[Dict[str, Any]]
    change_ids: Tuple[np.ndarray, np.ndarray]
    dropped: List[Dict[str, Any]]


def _masks_for(g0, g1, changed, geometric, cams, tau_mask):
    ind = [indicators(c, g).to(g0.device) for c, g in zip(changed, geometric)]
    return {k: render_change_masks(g0, ind[0], g1, ind[1], c, tau_mask) for k, c in cams.items()}


def compute(cfg: DiffCommandConfig, plan: Plan, inp: Inputs, log: Callable[[str], None] = print) -> Computed:
    """Run the chosen method; group instance decisions into physical changes (dropped fragments unmarked)."""
    dev = plan.device
    th, th_source, grid_rows = plan.thresholds, plan.thresholds_source, None
    torch.manual_seed(cfg.seed)
    g0, g1 = inp.m0.gaussians.to(dev), inp.m1.gaussians.to(dev)
    extractor = FeatureExtractor(dataclasses.replace(cfg.features, device=str(dev)))
    v = inp.views
    log(f"ns-plenoci-diff: {len(g0)} / {len(g1)} Gaussians, {len(v.sample_cams)} sample views, {len(v.eval_cams)} "
        f"evaluation views, features {extractor.name}, device {dev}")
    pcfg = preset_plenoci_config(Path(cfg.thresholds), cfg.plenoci)  # a calibrated preset may set tau2, T
    ecams = {k: c.to(device=dev) for k, c in v.eval_cams.items()}
    infos, picked, use_2d = None, None, False
    chk = resolved_check(cfg.instance_check, Path(cfg.thresholds))  # a calibrated preset may set max_largest_share
    if cfg.method == "plenoci":  # instances that cannot carry the gating: the 2D fallback (change.instance_check)
        picked = [gating_ids(g, chk) for g in (g0, g1)]
        infos = [dict(info, model=n) for (_, info), n in zip(picked, ("before", "after"))]
        use_2d = use_pairwise2d(infos)
        if use_2d:
            log("ns-plenoci-diff: " + "; ".join(f"{i['model']}: {i['reason']}" for i in infos if i.get("collapsed"))
                + " -> masks from the pairwise 2D baseline (--instance-check.collapsed-fallback pairwise2d)")
    if cfg.method == "plenoci" and not use_2d:
        with Progress() as prog:
            tasks: Dict[str, Any] = {}

            def progress(stage, i, n):
                if stage not in tasks:
                    tasks[stage] = prog.add_task(stage, total=n)
                prog.update(tasks[stage], completed=i)

            res = diff_models(g0, g1, [c.to(device=dev) for c in v.sample_cams], ecams, extractor, th, cfg.evidence,
                              pcfg, progress=progress, instance_check=chk, gating=picked,
                              record=inp.frame, grouping=cfg.grouping,
                              train_cams=v.train_cams)
        if cfg.grid_search:
            # the ids the gating used (instance ids, or superpoints where they had collapsed): decisions refer to them
            gg0, gg1 = (dataclasses.replace(g, instance_ids=i) for g, i in zip((g0, g1), res.gating_ids))
            t0 = time.time()
            geometry = ModelGeometry.of(gg0, gg1, inp.frame)
            th, grid_rows = grid_search(gg0, gg1, res.evidence, ecams, Path(cfg.gt), th, geometry=geometry,
                                        grouping=cfg.grouping)
            th_source = f"tuned on this scene (grid search against {Path(cfg.gt).resolve()})"
            d = decide(res.evidence.models, res.gating_ids, (g0.opacity(), g1.opacity()), th, geometry, cfg.grouping)
            res = dataclasses.replace(res, thresholds=th, changed=d.changed, geometric=d.geometric,
                                      decisions=d.decisions, changes=d.changes, change_ids=d.change_ids,
                                      dropped=d.dropped, masks=_masks_for(g0, g1, d.changed, d.geometric, ecams,
                                                                          th.tau_mask))
            res.seconds["grid_search"] = time.time() - t0
        changes, ids, dropped = res.changes, res.change_ids, res.dropped
    else:
        t0 = time.time()
        masks = pairwise_2d(g0, g1, ecams, extractor, cfg.baseline) if cfg.method == "pairwise2d" or use_2d else \
            primitive_space(g0, g1, ecams, cfg.baseline)
        n0, n1 = len(g0), len(g1)
        z = torch.zeros
        res = DiffResult(evidence=None, thresholds=th, changed=(z(n0, dtype=torch.bool), z(n1, dtype=torch.bool)),
                         geometric=(z(n0, dtype=torch.bool), z(n1, dtype=torch.bool)), decisions=[], masks=masks,
                         seconds={"masks": time.time() - t0}, instance_paths=infos or [])
        changes, ids, dropped = [], (np.full(n0, -1), np.full(n1, -1)), []
    return Computed(res, g0, g1, extractor, pcfg, th, th_source, grid_rows, changes, ids, dropped)


# ---------------------------------------------------------------------------------------------------- 3. write


def _save_png(path: Path, img: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), img):
        raise OSError(f"could not write {path}")


def write_ply(path: Path, g: Gaussians, classes: np.ndarray, model: np.ndarray,
              change_id: Optional[np.ndarray] = None) -> None:
    """Standard 3DGS PLY (INRIA layout: x y z nx ny nz f_dc_* f_rest_* opacity scale_* rot_*, model frame) plus
    uint8 ``change_class`` (1 geometric, 2 appearance), uint8 ``model`` (0 before, 1 after) and int32 ``change_id``
    (the ``id`` in changes.json)."""
    n = len(g)
    rest = g.features_rest.detach().cpu().numpy()  # [N,K,3] -> channel-major [N, 3*K] as INRIA
    rest = rest.transpose(0, 2, 1).reshape(n, 3 * rest.shape[1])
    cols = [("x", g.means[:, 0]), ("y", g.means[:, 1]), ("z", g.means[:, 2])]
    arrs: List[Tuple[str, np.ndarray]] = [(k, v.detach().cpu().numpy()) for k, v in cols]
    arrs += [("nx", np.zeros(n)), ("ny", np.zeros(n)), ("nz", np.zeros(n))]
    dc = g.features_dc.detach().cpu().numpy()
    arrs += [(f"f_dc_{i}", dc[:, i]) for i in range(3)]
    arrs += [(f"f_rest_{i}", rest[:, i]) for i in range(rest.shape[1])]
    arrs += [("opacity", g.opacities.reshape(-1).detach().cpu().numpy())]
    sc = g.scales.detach().cpu().numpy()
    q = g.quats.detach().cpu().numpy()
    arrs += [(f"scale_{i}", sc[:, i]) for i in range(3)] + [(f"rot_{i}", q[:, i]) for i in range(4)]
    dtype = [(k, "<f4") for k, _ in arrs] + [("change_class", "u1"), ("model", "u1"), ("change_id", "<i4")]
    data = np.empty(n, dtype=dtype)
    for k, v in arrs:
        data[k] = v.astype(np.float32)
    data["change_class"] = classes.astype(np.uint8)
    data["model"] = model.astype(np.uint8)
    data["change_id"] = (np.full(n, -1) if change_id is None else change_id).astype(np.int32)
    header = "ply\nformat binary_little_endian 1.0\n" + f"element vertex {n}\n"
    header += "".join(f"property float {k}\n" for k, _ in arrs)
    header += "property uchar change_class\nproperty uchar model\nproperty int change_id\nend_header\n"
    with open(path, "wb") as fh:
        fh.write(header.encode("ascii"))
        fh.write(data.tobytes())


def _pad_rest(g0: Gaussians, g1: Gaussians):
    K = max(g0.features_rest.shape[1], g1.features_rest.shape[1])

    def pad(r):
        return torch.cat([r, r.new_zeros(r.shape[0], K - r.shape[1], 3)], 1)

    return pad(g0.features_rest), pad(g1.features_rest)


def _write_masks_and_overlays(tmp: Path, comp: Computed, views: Views) -> Dict[str, Any]:
    res, g0, g1 = comp.res, comp.g0, comp.g1
    ids = [torch.as_tensor(i, device=g0.device) for i in comp.change_ids]
    sizes = set()
    for stem, m in res.masks.items():
        for k in ("binary", "geometric", "appearance"):
            _save_png(tmp / "masks" / k / f"{stem}.png", (m[k].cpu().numpy() * 255).astype(np.uint8))
        cls = m["classes"].cpu().numpy()
        _save_png(tmp / "masks" / "classes" / f"{stem}.png", cls.astype(np.uint8))
        photo = cv2.imread(str(views.eval_images[stem]), cv2.IMREAD_COLOR)
        if photo is None:
            raise DiffInputError(f"{views.eval_images[stem]}: the after capture's image cannot be read")
        idmap = render_change_ids(g0, ids[0], g1, ids[1], views.eval_cams[stem], len(comp.changes),
                                  res.thresholds.tau_mask) if comp.changes else None
        if idmap is not None:
            idmap = np.where(cls > 0, idmap.cpu().numpy(), -1)
        img = overlay(photo[..., ::-1], cls, idmap)
        sizes.add((photo.shape[1], photo.shape[0]))
        _save_png(tmp / "overlays" / f"{stem}.png", np.ascontiguousarray(img[..., ::-1]))
    w, h = sorted(sizes)[0] if sizes else (0, 0)
    return {"capture_resolution": [w, h], "enlarged": enlargement(w),
            "note": "the after capture's photo at its resolution (enlarged by the integer factor 'enlarged', nearest, "
                    "when narrower than 480 px), geometric: solid outline + / hatching, appearance: dashed outline + "
                    "\\ hatching, #k = change id; legend band below"}


COLOUR_GATES = ("shading < tau_shade", "colour < tau_colour")
"""The detection gates that read the Gaussians' colours against the other model's (the shading and colour tests)."""


def _unmarked_by(comp: Computed, frame: Dict[str, Any], keep) -> List[Dict[str, Any]]:
    """The instances that would have been marked changed but for the colour-reading gates: every gate they fail is one
    of :data:`COLOUR_GATES`, and ``keep(failed gates)`` holds. Per instance: model, id, Gaussians, score, shading
    ratio q, colour ratio c, vacancy, and the world-frame box of its Gaussians' centres as changes.json gives one."""
    th, out = comp.thresholds, []
    for d in comp.res.decisions:
        failed = d.failed_gates(th)
        if not failed or any(x not in COLOUR_GATES for x in failed) or not keep(failed):
            continue
        g, ids = (comp.g0, comp.g1)[d.model], comp.res.gating_ids[d.model]
        sel = (ids.cpu() == d.instance).numpy() if ids is not None else np.zeros(len(g), dtype=bool)
        box = box_of(to_world(g.means.detach().cpu().numpy()[sel], frame)) if sel.any() else None
        out.append({"model": ("before", "after")[d.model], "instance": d.instance, "n_primitives": d.n_primitives,
                    "score": d.score, "shading": d.shading, "colour": d.colour, "vacancy": d.vacancy, "box": box})
    return out


def light_changes(comp: Computed, frame: Dict[str, Any]) -> List[Dict[str, Any]]:
    """The instances that would have been marked changed but for the shading test (``Thresholds.tau_shade``; the
    colour test may have failed them too): their colour change is one brightness factor, a shadow or a light that
    moved (report.json ``light_changes``)."""
    return _unmarked_by(comp, frame, lambda failed: "shading < tau_shade" in failed)


def same_colour(comp: Computed, frame: Dict[str, Any]) -> List[Dict[str, Any]]:
    """The instances that would have been marked changed but for the colour test alone (``Thresholds.tau_colour``):
    rays through them changed, their own colours did not (report.json ``same_colour``)."""
    return _unmarked_by(comp, frame, lambda failed: failed == ["colour < tau_colour"])


def _report(cfg: DiffCommandConfig, plan: Plan, inp: Inputs, comp: Computed, out_dir: Path,
            seconds: Dict[str, float], overlays: Dict[str, Any],
            render_backend: Optional[Dict[str, Any]] = None) -> Dict[str, Any]:
    m0, m1, dev = inp.m0, inp.m1, plan.device
    cams = inp.views.eval_cams
    first = next(iter(cams.values()))
    return {
        "output": str(out_dir),
        "before": str(m0.config_path), "after": str(m1.config_path),
        "checkpoints": [str(m0.ckpt_path), str(m1.ckpt_path)],
        "captures": [str(plan.before.capture), str(plan.after.capture)],
        "paths": "absolute",
        "method": cfg.method, "grid_search": comp.grid_rows,
        "thresholds": comp.thresholds.to_dict() if cfg.method == "plenoci" else dataclasses.asdict(cfg.baseline),
        "thresholds_source": comp.thresholds_source if cfg.method == "plenoci" else "baseline defaults (BaselineConfig)",
        "thresholds_provenance": preset_provenance(Path(cfg.thresholds)) if cfg.method == "plenoci" else None,
        "plenoci": comp.pcfg.to_dict(), "evidence": dataclasses.asdict(cfg.evidence),
        # what rendered (pcfg's "backend" is what was asked for, e.g. "auto"): renders per backend in this run
        "render_backend": render_backend,
        "feature_backend": comp.extractor.describe(),
        "mask_source": {"before": m0.meta.get("masks"), "after": m1.meta.get("masks")},
        "oracle": bool((m0.meta.get("masks") or {}).get("oracle") or (m1.meta.get("masks") or {}).get("oracle")),
        "world_frame": inp.frame, "sample_views": inp.views.sample_names, "evaluation_views": list(cams),
        "resolution": [first.width, first.height], "overlays": overlays,
        "n_gaussians": [len(comp.g0), len(comp.g1)], "n_changes": len(comp.changes),
        "instance_path": comp.res.instance_paths if cfg.method == "plenoci" else None,
        "light_changes": light_changes(comp, inp.frame) if cfg.method == "plenoci" else None,
        "same_colour": same_colour(comp, inp.frame) if cfg.method == "plenoci" else None,
        "grouping": dataclasses.asdict(cfg.grouping), "n_dropped_fragments": len(comp.dropped),
        # per model: anchor fraction f_t and the occupancy gates after anchor_fraction_ref's scaling (gating.py)
        "occupancy_gates": comp.res.occupancy if cfg.method == "plenoci" else None,
        "n_edge_rays": comp.res.evidence.n_edge_rays if comp.res.evidence else None,
        "n_plenoci_rays": comp.res.evidence.n_plenoci_rays if comp.res.evidence else None,
        "n_edge_rays_unseen_by_other": (sum(v.get("edge_rays_unseen_by_other", 0) for v in comp.res.evidence.per_view)
                                        if comp.res.evidence and cfg.evidence.min_other_views > 0 else None),
        "seconds": seconds, "device": str(dev),
        "gpu": torch.cuda.get_device_name(dev) if dev.type == "cuda" else None,
        "peak_gpu_memory_gib": (torch.cuda.max_memory_allocated(dev) / 2**30) if dev.type == "cuda" else None,
        "host": platform.node(), "torch": torch.__version__, "seed": cfg.seed,
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
    }


def write(cfg: DiffCommandConfig, plan: Plan, inp: Inputs, comp: Computed, t_start: float,
          render_backend: Optional[Dict[str, Any]] = None) -> Path:
    """Write every output into a temporary sibling folder, then rename it into place (replacing an existing output
    only with --overwrite, only now that the new one is complete)."""
    t_write = time.time()
    out_dir, res, g0, g1 = plan.out_dir, comp.res, comp.g0, comp.g1
    with AtomicOutputDir(out_dir, cfg.overwrite) as tmp:
        overlays = _write_masks_and_overlays(tmp, comp, inp.views)
        frame = comp.changes[0] if comp.changes else {}
        doc = {"frame": frame.get("frame", "world frame of the capture's transforms.json (the pair's shared frame)"),
               "units": frame.get("units", "units of the capture's camera poses (metres for a metric capture)"),
               "box": "axis-aligned box of the Gaussians' centres: min, max, center, size",
               "min_primitives": cfg.grouping.min_primitives,
               "min_primitives_rule": "changed instances with fewer Gaussians are merged into an enclosing change of "
                                      "the same model, else dropped from every output (listed in dropped_fragments)",
               "ids": "id = change_id in changed_gaussians.ply and #id in overlays/",
               "changes": comp.changes, "dropped_fragments": comp.dropped}
        (tmp / "changes.json").write_text(json.dumps(doc, indent=2))
        torch.save({"before": indicators(res.changed[0], res.geometric[0]).cpu(),
                    "after": indicators(res.changed[1], res.geometric[1]).cpu(),
                    "channels": ["changed", "geometric", "appearance"],
                    "change_ids": [torch.as_tensor(i) for i in comp.change_ids]}, tmp / "change_channels.pt")
        # diagnostics / calibration hook (ns-plenoci-eval --diagnose, ns-plenoci-calibrate): the ray tables the
        # evidence was pooled from and the ids the gating used; plenoci_ns/change/evidence.py
        if res.evidence is not None:
            save_evidence(tmp / "evidence.pt", res.evidence, g0, g1, cfg.evidence, comp.pcfg,
                          inp.views.sample_names, gating_ids=res.gating_ids)
        cls0 = np.where(res.changed[0].cpu().numpy(), np.where(res.geometric[0].cpu().numpy(), 1, 2), 0)
        cls1 = np.where(res.changed[1].cpu().numpy(), np.where(res.geometric[1].cpu().numpy(), 1, 2), 0)
        sel0, sel1 = cls0 > 0, cls1 > 0
        gcat = Gaussians(*(torch.cat([a[torch.as_tensor(sel0, device=a.device)], b[torch.as_tensor(sel1, device=b.device)]])
                           for a, b in [(g0.means, g1.means), (g0.quats, g1.quats), (g0.scales, g1.scales),
                                        (g0.opacities.reshape(-1, 1), g1.opacities.reshape(-1, 1)),
                                        (g0.features_dc, g1.features_dc), _pad_rest(g0, g1)]))
        write_ply(tmp / "changed_gaussians.ply", gcat, np.concatenate([cls0[sel0], cls1[sel1]]),
                  np.concatenate([np.zeros(int(sel0.sum())), np.ones(int(sel1.sum()))]),
                  np.concatenate([comp.change_ids[0][sel0], comp.change_ids[1][sel1]]))
        seconds = {"load_and_validate": inp.seconds, **res.seconds}
        seconds["write"] = time.time() - t_write
        seconds["total"] = time.time() - t_start
        report = _report(cfg, plan, inp, comp, out_dir, seconds, overlays, render_backend)
        (tmp / "report.json").write_text(json.dumps(report, indent=2, default=str))
        (tmp / "report.md").write_text(_report_md(report, comp.changes))
    return out_dir


def run_diff(cfg: DiffCommandConfig, log: Callable[[str], None] = print) -> Path:
    """Validate, compute, write. Nothing existing is touched unless everything succeeded (and --overwrite)."""
    t_start = time.time()
    renders_before = backends_used()
    plan = validate(cfg)
    if plan.device.type == "cuda":
        torch.cuda.reset_peak_memory_stats(plan.device)
    inp = load_inputs(plan, cfg.n_sample_views)
    comp = compute(cfg, plan, inp, log)
    used = {k: v - renders_before.get(k, 0) for k, v in backends_used().items() if v > renders_before.get(k, 0)}
    rb = {"requested": comp.pcfg.backend, "used": used, "build_failures": build_failures()}
    out = write(cfg, plan, inp, comp, t_start, rb)
    for o in comp.res.occupancy if cfg.method == "plenoci" else []:
        if o["below_fit_range"]:
            log(f"ns-plenoci-diff: WARNING: the {o['model']} model's anchor fraction f_t {o['anchor_fraction']:.3f} "
                f"is under {FIT_MIN_ANCHOR_FRACTION}, the sparsest model the preset's occupancy gate was fitted on: "
                "it is denser than the benchmark's models, where the preset is least reliable (README, 'Models much "
                "denser'; report.json occupancy_gates)")
    log(f"ns-plenoci-diff: {len(comp.changes)} changes -> {out}/ ({time.time() - t_start:.1f} s)")
    return out


def _fmt_vec(v) -> str:
    return "(" + ", ".join(f"{x:.3f}" for x in v) + ")"


def _report_md(r: Dict[str, Any], changes: List[Dict[str, Any]]) -> str:
    fb = r["feature_backend"]
    reason = fb.get("fallback_reason")
    lines = [f"# ns-plenoci-diff report ({r['date']}, method {r['method']})", "",
             f"- before: `{r['before']}`", f"- after: `{r['after']}`",
             f"- thresholds ({r['thresholds_source']}): " + ", ".join(f"{k}={v}" for k, v in r["thresholds"].items()),
             f"- feature backend: {fb['name']}"
             + (f" (fallback: {reason.split('. ')[0]}; README 'DINOv2 weights' says how to provide them)"
                if reason else ""),
             f"- mask source: before {((r['mask_source']['before'] or {}).get('source'))}, after "
             f"{((r['mask_source']['after'] or {}).get('source'))}" + (" -- ORACLE instance masks" if r["oracle"] else ""),
             *([f"- gating on: " + "; ".join(f"{p['model']} {p['path']} ({p['reason']})" for p in r["instance_path"])]
               if r.get("instance_path") else []),
             *([f"- occupancy gates: " + "; ".join(
                 f"{o['model']} f_t {o['anchor_fraction']:.3f}, tau_anc {o['tau_anc']:.3f}, tau_anc_geo "
                 f"{o['tau_anc_geo']:.3f}" + (f" (scaled by {o['gate_scale']:.2f}: f_t < anchor_fraction_ref "
                                              f"{o['anchor_fraction_ref']})" if o["gate_scale"] < 1 else "")
                 + (" -- denser than every model the preset was fitted on" if o.get("below_fit_range") else "")
                 for o in r["occupancy_gates"])] if r.get("occupancy_gates") else []),
             f"- resolution {r['resolution'][0]}x{r['resolution'][1]}, {len(r['sample_views'])} sample views, "
             f"{len(r['evaluation_views'])} evaluation views, device {r['device']}" + (f" ({r['gpu']})" if r["gpu"] else ""),
             *([f"- renderer: {', '.join(f'{k} ({v} renders)' for k, v in rb['used'].items()) or 'none'}"
                f" (asked for: {rb['requested']})"
                + "".join(f"; {k} build FAILED: {v.splitlines()[1] if len(v.splitlines()) > 1 else v}"
                          for k, v in rb["build_failures"].items())] if (rb := r.get("render_backend")) else []),
             "", "## Timings (s)", "", "| stage | seconds |", "|---|---|"]
    lines += [f"| {k} | {v:.2f} |" for k, v in r["seconds"].items()]
    if r.get("peak_gpu_memory_gib") is not None:
        lines += ["", f"Peak GPU memory (torch allocator): {r['peak_gpu_memory_gib']:.2f} GiB"]
    lines += ["", f"## Changes ({len(changes)})", "",
              "Boxes: centre of the axis-aligned box of the Gaussians' centres, in the world frame of the capture's "
              "transforms.json (units of its camera poses). Fragments under "
              f"{r['grouping']['min_primitives']} Gaussians are merged or dropped ({r['n_dropped_fragments']} dropped, "
              "see changes.json).", "",
              "Class evidence per side: mean w_geo over its PlenoCI rays (geometric from tau_wgeo) and vacancy "
              "(share of its Gaussians with no surface of the other model near them; geometric from tau_vac); "
              "gating.py defines both.", "",
              "| id | kind | class | seen by | before centre | after centre | displacement | Gaussians | "
              "mean w_geo / vacancy |",
              "|---|---|---|---|---|---|---|---|---|"]
    for c in changes:
        b, a = c.get("before"), c.get("after")
        ev = "; ".join(f"{n} {x['mean_w_geo']:.2f} / {x['vacancy']:.2f}" for n, x in (("before", b), ("after", a)) if x)
        lines.append(f"| {c['id']} | {c['kind']} | {c['class']} | {', '.join(c['seen_by'])} | "
                     f"{_fmt_vec(b['box']['center']) if b else '-'} | {_fmt_vec(a['box']['center']) if a else '-'} | "
                     f"{_fmt_vec(c['displacement']) if 'displacement' in c else '-'} | "
                     f"{(b or {}).get('n_primitives', 0) + (a or {}).get('n_primitives', 0)} | {ev} |")
    light = r.get("light_changes") or []
    if light:
        lines += ["", f"## Not marked: changes of light ({len(light)})", "",
                  "Instances whose change passed every detection gate but one brightness factor explains their colour "
                  "change (a shadow or a light that moved; the shading test, tau_shade in the thresholds above): "
                  "shading ratio q < tau_shade, and the other model has a surface there (vacancy < tau_vac).", "",
                  "| model | instance | Gaussians | score | shading q | vacancy | box centre |", "|---|---|---|---|---|---|---|"]
        lines += [f"| {x['model']} | {x['instance']} | {x['n_primitives']} | {x['score']:.3f} | {x['shading']:.2f} | "
                  f"{x['vacancy']:.2f} | {_fmt_vec(x['box']['center']) if x['box'] else '-'} |" for x in light]
    same = r.get("same_colour") or []
    if same:
        lines += ["", f"## Not marked: colours unchanged ({len(same)})", "",
                  "Instances whose change passed every detection gate but whose Gaussians differ from the other model's "
                  "nearest ones by less than tau_colour times the pair's typical difference (the colour test, "
                  "tau_colour in the thresholds above): the rays through them changed, their colours and place did not "
                  "(a fragment beside a change, an edge the two models reconstruct differently).", "",
                  "| model | instance | Gaussians | score | colour c | vacancy | box centre |", "|---|---|---|---|---|---|---|"]
        lines += [f"| {x['model']} | {x['instance']} | {x['n_primitives']} | {x['score']:.3f} | "
                  f"{x['colour']:.2f} | {x['vacancy']:.2f} | {_fmt_vec(x['box']['center']) if x['box'] else '-'} |"
                  for x in same]
    return "\n".join(lines) + "\n"
