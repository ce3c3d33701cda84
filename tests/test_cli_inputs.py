"""Inputs that cannot be confused and outputs a person can read (issue 13), on fast fixtures.

The runs are :func:`plenoci_ns.splat.synthetic.write_reference_run`: real plenoci-splat run folders (config.yml,
world-frame record, checkpoint) holding the ground-truth Gaussians of the box pair, so nothing is trained. One real
diff (2 sample views, CPU, fallback features) checks the written outputs; everything else refuses before work.
"""

from __future__ import annotations

import json
import os
import shutil
import stat
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from plenoci_ns.change.changes import GroupingConfig, group_changes, to_world
from plenoci_ns.change.features import FeatureConfig
from plenoci_ns.change.gating import InstanceDecision
from plenoci_ns.change.overlay import CLASS_RGB, enlargement, overlay
from plenoci_ns.change.run import DiffCommandConfig, DiffInputError, read_thresholds, run_diff, validate
from plenoci_ns.eval.metrics import EvalError, evaluate_scene
from plenoci_ns.render import Gaussians
from plenoci_ns.splat.runs import load_run_config
from plenoci_ns.splat.synthetic import write_box_pair, write_reference_run

REPO = Path(__file__).resolve().parents[1]
W, H = 32, 24


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    torch.set_num_threads(2)
    root = tmp_path_factory.mktemp("cli")
    info = write_box_pair(root / "pair", n_views=10, width=W, height=H)
    cfgs = {k: write_reference_run(root / "pair" / k, info[k]["scene"], root / "runs") for k in ("before", "after")}
    return root, cfgs


def _cfg(before, after, out, **kw):
    return DiffCommandConfig(before=before, after=after, output=out, device="cpu",
                             features=FeatureConfig(backend="fallback", device="cpu"), **kw)


@pytest.fixture
def no_loading(monkeypatch):
    """Fail the test if a checkpoint is loaded (the refusals must come before anything heavy)."""
    import plenoci_ns.change.run as run_mod

    def boom(*a, **k):
        raise AssertionError("a checkpoint was loaded before the input was refused")

    monkeypatch.setattr(run_mod, "load_model", boom)
    monkeypatch.setattr(run_mod, "load_checkpoint_dict", boom)


# ------------------------------------------------------------------------------------------- refusals (no loading)


def test_swapped_captures_are_refused_unless_allowed(runs, tmp_path, no_loading):
    _, c = runs
    with pytest.raises(DiffInputError, match=r"captures swapped: --before .* trained on .*after.*Exchange --before and "
                                             r"--after \(or pass --allow-swapped"):
        run_diff(_cfg(c["after"], c["before"], tmp_path / "o"))
    plan = validate(_cfg(c["after"], c["before"], tmp_path / "o", allow_swapped=True))
    assert plan.before.config_path == c["after"].resolve()
    assert not (tmp_path / "o").exists()


def test_identical_checkpoints_are_refused(runs, tmp_path, no_loading):
    root, c = runs
    with pytest.raises(DiffInputError, match="same checkpoint"):
        run_diff(_cfg(c["before"], c["before"], tmp_path / "o"))
    copy = tmp_path / "copy" / "after" / "plenoci-splat" / "x"
    shutil.copytree(c["before"].parent, copy)
    with pytest.raises(DiffInputError, match="byte-identical"):
        run_diff(_cfg(c["before"], copy / "config.yml", tmp_path / "o", allow_swapped=True))


@pytest.mark.parametrize("text, match", [
    (None, "no such file"),
    ("thresholds: [1, 2\n", "not valid YAML at line"),
    ("tau_inst: 0.3\n", r"at the top level; put them under a `thresholds:` section"),
    ("other: 1\n", r"no `thresholds:` section \(top-level keys: \['other'\]\)"),
    ("thresholds: {}\n", "empty or not a mapping"),
    ("thresholds:\n  tau_insta: 0.3\n", r"unknown key\(s\) tau_insta \(did you mean tau_inst\?\)"),
    ("thresholds:\n  tau_inst: high\n", "is not a number"),
])
def test_bad_thresholds_files_are_refused_with_the_file_named(runs, tmp_path, no_loading, text, match):
    _, c = runs
    p = tmp_path / "th.yaml"
    if text is not None:
        p.write_text(text)
    with pytest.raises(DiffInputError, match=match) as e:
        run_diff(_cfg(c["before"], c["after"], tmp_path / "o", thresholds=p))
    assert str(p) in str(e.value)


def test_a_partial_thresholds_file_is_used_and_reported():
    default, src = read_thresholds(Path(REPO / "configs" / "change.yaml"))
    assert src == "global preset"
    p = Path(os.environ.get("TMPDIR", "/tmp")) / f"plenoci-th-{os.getpid()}.yaml"
    p.write_text("thresholds:\n  tau_inst: 0.4\n")
    try:
        th, src = read_thresholds(p)
    finally:
        p.unlink()
    assert th.tau_inst == 0.4 and th.tau_anc == default.tau_anc
    assert src.startswith(f"user file {p.resolve()}") and "tau_inst" in src


def _cli(module, *args, cwd=None):
    env = dict(os.environ, PYTHONPATH=str(REPO), OMP_NUM_THREADS="2")
    env.pop("PLENOCI_TRACEBACK", None)
    return subprocess.run([sys.executable, "-m", f"plenoci_ns.scripts.{module}", *map(str, args)], cwd=cwd or REPO,
                          env=env, capture_output=True, text=True, timeout=300)


def test_input_errors_print_one_line_and_no_traceback(runs, tmp_path):
    root, c = runs
    r = _cli("diff", "--before", c["before"], "--after", c["after"], "--output", tmp_path / "o", "--thresholds",
             tmp_path / "missing.yaml")
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert lines == [f"ns-plenoci-diff: error: --thresholds {tmp_path / 'missing.yaml'}: no such file. Pass a YAML "
                     "file with a `thresholds:` section (see " + str(REPO / "configs" / "change.yaml")
                     + " for the format), or leave --thresholds out for the global preset."], lines
    r = _cli("eval", "--pred", tmp_path / "nothing", "--gt", root / "pair" / "after" / "change")
    assert r.returncode != 0 and "Traceback" not in r.stderr and "nothing" in r.stderr
    r = _cli("view", tmp_path / "nothing")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    last = r.stderr.strip().splitlines()[-1]  # (nerfstudio's imports may warn before it)
    assert last.startswith("ns-plenoci-view: error:") and "report.json not found" in last


# ------------------------------------------------------------------------------------------- eval ground truth


def _pred(root: Path, stems, hw, report=None):
    for s in stems:
        (root / "masks" / "binary").mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(root / "masks" / "binary" / f"{s}.png"), np.zeros(hw, np.uint8))
    if report is not None:
        (root / "report.json").write_text(json.dumps(report))
    return root


def test_eval_refuses_ground_truth_that_is_not_for_the_predicted_views(runs, tmp_path):
    root, _ = runs
    pair = root / "pair"
    stems = sorted(p.stem for p in (pair / "after" / "change").glob("*.png"))
    rep = {"captures": [str(pair / "before"), str(pair / "after")], "evaluation_views": stems}
    pred = _pred(tmp_path / "pred", stems, (H, W), rep)
    assert evaluate_scene(pred, pair / "after" / "change")["kind"] == "change"
    with pytest.raises(EvalError, match=r"before capture, which has no ground truth; pass --gt .*after/change"):
        evaluate_scene(pred, pair / "before")
    other = tmp_path / "other"
    shutil.copytree(pair / "after", other / "after")
    with pytest.raises(EvalError, match="says the predictions are views of"):
        evaluate_scene(pred, other / "after" / "change")
    lone = _pred(tmp_path / "lone", ["x1", "x2"], (H, W))
    with pytest.raises(EvalError, match="none of its .* evaluation views"):
        evaluate_scene(lone, pair / "after" / "change")


def test_eval_refuses_another_aspect_ratio_unless_resize(runs, tmp_path):
    root, _ = runs
    gt = root / "pair" / "after" / "change"
    stems = sorted(p.stem for p in gt.glob("*.png"))
    half = _pred(tmp_path / "half", stems, (H // 2, W // 2))
    assert evaluate_scene(half, gt)["resolution"]["mask_files_wh"] == [[W // 2, H // 2]]  # same aspect: resized
    transposed = _pred(tmp_path / "t", stems, (W, H))
    with pytest.raises(EvalError, match=r"another aspect ratio .* pass --resize"):
        evaluate_scene(transposed, gt)
    r = evaluate_scene(transposed, gt, allow_aspect_change=True)
    assert any("another aspect ratio" in w for w in r["warnings"])
    r = _cli("eval", "--pred", transposed, "--gt", gt)
    assert r.returncode != 0 and "--resize" in r.stderr and "Traceback" not in r.stderr
    assert _cli("eval", "--pred", transposed, "--gt", gt, "--resize").returncode == 0


# ------------------------------------------------------------------------------------------- paths from anywhere


def test_run_config_with_relative_paths_is_read_from_any_folder(runs, tmp_path, monkeypatch):
    from nerfstudio.engine.trainer import TrainerConfig

    from plenoci_ns.splat.config import tiny_trainer_config

    root, _ = runs
    work = tmp_path / "work"
    shutil.copytree(root / "pair" / "after", work / "pair" / "after")
    monkeypatch.chdir(work)
    cfg = tiny_trainer_config(Path("pair/after"), Path("outputs"), steps=1)
    cfg.set_timestamp()
    TrainerConfig.save_config(cfg)  # nerfstudio's own: relative paths as typed
    run_dir = work / cfg.get_base_dir()
    assert "data: &id" in (run_dir / "config.yml").read_text() and not Path(cfg.data).is_absolute()
    monkeypatch.chdir(tmp_path)
    _, loaded = load_run_config(run_dir / "config.yml")
    assert Path(loaded.pipeline.datamanager.data) == (work / "pair" / "after").resolve()
    assert loaded.get_base_dir() == run_dir.resolve()
    assert loaded.get_checkpoint_dir() == run_dir.resolve() / "nerfstudio_models"
    # new runs store absolute paths (PlenociTrainerConfig.save_config)
    monkeypatch.chdir(work)
    cfg2 = tiny_trainer_config(Path("pair/after"), Path("outputs2"), steps=1)
    cfg2.set_timestamp()
    cfg2.save_config()
    text = (work / "outputs2").glob("*/plenoci-splat/*/config.yml").__next__().read_text()
    assert str((work / "pair" / "after").resolve()).split("/")[-1] in text
    assert Path(cfg2.data).is_absolute() and Path(cfg2.output_dir).is_absolute()


# ------------------------------------------------------------------------------------------- changes.json


def _gaussians(parts):
    """Gaussians from [(centres [n,3], rgb, instance id)]: flat, opaque, SH degree 0."""
    means = torch.cat([torch.as_tensor(p, dtype=torch.float32) for p, _, _ in parts])
    n = means.shape[0]
    dc = torch.cat([((torch.tensor(c, dtype=torch.float32) - 0.5) / 0.28209479177387814).expand(len(p), 3)
                    for p, c, _ in parts])
    ids = torch.cat([torch.full((len(p),), i, dtype=torch.long) for p, _, i in parts])
    return Gaussians(means, torch.tensor([[1.0, 0, 0, 0]]).expand(n, 4).clone(), torch.full((n, 3), -3.0),
                     torch.full((n, 1), 4.0), dc, torch.zeros(n, 0, 3), instance_ids=ids)


def _cube(centre, size, n=4):
    t = (torch.arange(n, dtype=torch.float32) / (n - 1) - 0.5) * size
    g = torch.stack(torch.meshgrid(t, t, t, indexing="ij"), -1).reshape(-1, 3)
    return g + torch.tensor(centre, dtype=torch.float32)


def _dec(model, inst, geometric, n):
    return InstanceDecision(model=model, instance=inst, n_primitives=n, n_anchors=n, score=0.5, psi=0.5, changed=True,
                            geo_score=0.3 if geometric else 0.0, geo_psi=0.0, geo_mass=2.0, mean_wgeo=0.8 if geometric
                            else 0.1, n_plenoci_rays=10, geometric=geometric)


def test_changes_json_groups_a_move_into_one_change_in_the_world_frame():
    # model frame = world scaled by 0.5 and shifted by (1, 0, 0): x_model = 0.5 (x + t)
    rec = {"transform": [[1, 0, 0, 1.0], [0, 1, 0, 0], [0, 0, 1, 0]], "scale": 0.5}
    red, green = (0.85, 0.15, 0.1), (0.1, 0.7, 0.2)
    # before: red cube (inst 1) at A, green cube (inst 2), a 5-Gaussian fragment (inst 3) inside the green cube's
    # box, a lone 5-Gaussian fragment (inst 4). after: red cube at B (inst 7), green cube repainted (inst 8).
    A, B = np.array([0.2, 0.1, 0.1]), np.array([0.4, -0.2, 0.1])  # model frame
    g0 = _gaussians([(_cube(A, 0.1), red, 1), (_cube((-0.3, 0, 0.1), 0.1), green, 2),
                     (_cube((-0.3, 0, 0.1), 0.02, 2)[:5], green, 3), (_cube((0.6, 0.6, 0.6), 0.02, 2)[:5], red, 4)])
    g1 = _gaussians([(_cube(B, 0.1), red, 7), (_cube((-0.3, 0, 0.1), 0.1), (0.9, 0.8, 0.1), 8)])
    decisions = [_dec(0, 1, True, 64), _dec(0, 2, False, 64), _dec(0, 3, False, 5), _dec(0, 4, False, 5),
                 _dec(1, 7, True, 64), _dec(1, 8, False, 64)]
    changes, (id0, id1), dropped = group_changes(decisions, g0, g1, rec, GroupingConfig(min_primitives=32))
    assert [c["kind"] for c in changes] == ["moved", "appearance"]
    move, paint = changes
    assert move["seen_by"] == ["before", "after"] and move["class"] == "geometric"
    wa, wb = to_world(A[None], rec)[0], to_world(B[None], rec)[0]
    assert np.allclose(wa, A / 0.5 - [1, 0, 0]) and np.allclose(move["before"]["box"]["center"], wa, atol=1e-5)
    assert np.allclose(move["displacement"], wb - wa, atol=1e-5)
    assert move["before"]["box"]["size"] == pytest.approx([0.2, 0.2, 0.2], abs=1e-5)  # world units: model / 0.5
    assert "units of the capture's camera poses" in move["units"]
    assert paint["before"]["merged_fragments"] == [3] and paint["before"]["n_primitives"] == 69
    assert [(d["instance"], d["n_primitives"]) for d in dropped] == [(4, 5)]
    # the same ids per Gaussian: 64 + 64 for the move, 69 + 64 for the repaint, the dropped fragment unmarked
    assert (id0 == 0).sum() == 64 and (id1 == 0).sum() == 64 and (id0 == 1).sum() == 69 and (id1 == 1).sum() == 64
    assert (id0[-5:] == -1).all()
    keep_all, _, none = group_changes(decisions, g0, g1, rec, GroupingConfig(min_primitives=0))
    assert none == [] and len(keep_all) == 4  # move, repaint, and the two fragments on their own


# ------------------------------------------------------------------------------------------- overlays


def test_overlay_marks_read_on_any_scene_colour_and_carry_a_legend():
    cls = np.zeros((24, 32), np.uint8)
    cls[4:14, 4:14] = 1
    cls[10:20, 18:30] = 2
    ids = np.where(cls > 0, (cls == 2).astype(np.int32), -1)
    for bg in ((255, 0, 0), (0, 0, 255), (0, 0, 0), (255, 255, 255)):
        img = overlay(np.full((24, 32, 3), bg, np.uint8), cls, ids)
        k = enlargement(32)
        assert img.shape[1] == 32 * k and img.shape[0] > 24 * k  # enlarged to >= 480 px wide, legend band below
        top = img[: 24 * k]
        for c in (1, 2):
            region = np.repeat(np.repeat(cls == c, k, 0), k, 1)
            px = top[region].reshape(-1, 3)
            for colour in ((0, 0, 0), (255, 255, 255), CLASS_RGB[c]):
                assert (px == colour).all(-1).mean() > 0.02, (bg, c, colour)  # black, white and class strokes
        assert (top[~np.repeat(np.repeat(cls > 0, k, 0), k, 1)] == bg).all(-1).mean() > 0.8  # no tint elsewhere
        band = img[24 * k:]
        assert (band == 255).all(-1).mean() > 0.6 and (band == 0).all(-1).any()  # white legend with black text


# ------------------------------------------------------------------------------------------- one real diff


@pytest.fixture(scope="module")
def diff_out(runs, tmp_path_factory):
    """A real ns-plenoci-diff (2 sample views, CPU, features 'auto' -> the fallback here), run from another folder."""
    root, c = runs
    elsewhere = tmp_path_factory.mktemp("elsewhere")
    cwd = os.getcwd()
    lines = []
    os.chdir(elsewhere)
    try:
        out = run_diff(DiffCommandConfig(before=c["before"], after=c["after"], output=Path("diff"), device="cpu",
                                         n_sample_views=2, features=FeatureConfig(device="cpu")), log=lines.append)
    finally:
        os.chdir(cwd)
    return root, elsewhere / "diff", lines


def test_diff_outputs_are_absolute_readable_and_consistent(diff_out):
    root, out, lines = diff_out
    rep = json.loads((out / "report.json").read_text())
    for p in [rep["output"], rep["before"], rep["after"], *rep["checkpoints"], *rep["captures"]]:
        assert Path(p).is_absolute() and Path(p).exists(), p
    um = os.umask(0)
    os.umask(um)
    assert stat.S_IMODE(out.stat().st_mode) == 0o777 & ~um  # not mkdtemp's 0700
    doc = json.loads((out / "changes.json").read_text())
    assert "units of the capture's camera poses" in doc["units"] and doc["min_primitives"] == 32
    ids = {c["id"] for c in doc["changes"]}
    assert ids == set(range(len(doc["changes"])))
    # the PLY carries the same ids
    ply = (out / "changed_gaussians.ply").read_bytes()
    head, body = ply.split(b"end_header\n", 1)
    props = [ln.split()[1:] for ln in head.decode().splitlines() if ln.startswith("property")]
    dt = np.dtype([(n, {"float": "<f4", "uchar": "u1", "int": "<i4"}[t]) for t, n in props])
    v = np.frombuffer(body, dtype=dt)
    assert set(np.unique(v["change_id"]).tolist()) == ids and (v["change_class"] > 0).all()
    # the moved red box is one change with a displacement in the world frame (box centres (-0.45,-0.3) -> (-0.6,0.25))
    moved = [c for c in doc["changes"] if c["kind"] == "moved"]
    assert len(moved) == 1, [(c["kind"], c["seen_by"]) for c in doc["changes"]]
    assert np.allclose(moved[0]["displacement"][:2], [-0.15, 0.55], atol=0.05)
    # both sides of the move are geometric in the PLY (and so in the masks), whatever the gating said
    assert (v["change_class"][v["change_id"] == moved[0]["id"]] == 1).all()
    # overlays: the after photo at its resolution (enlarged to >= 480 px), a legend band below
    for f in sorted((out / "overlays").glob("*.png")):
        im = cv2.imread(str(f))
        k = enlargement(W)
        assert im.shape[1] == W * k and im.shape[0] > H * k
    assert rep["overlays"]["capture_resolution"] == [W, H] and rep["overlays"]["enlarged"] == enlargement(W)
    # the fallback is named once, in one line, in the log; report.md says it in one line too
    md = (out / "report.md").read_text()
    assert sum("DINOv2" in ln for ln in md.splitlines()) == 1 and "Provide them either" not in md
    assert not any("DINOv2" in ln for ln in lines)  # run_diff's own log does not repeat it


def test_fallback_warning_is_one_line_once(caplog, tmp_path):
    from plenoci_ns.change.features import FeatureExtractor

    with caplog.at_level("WARNING"):
        fe = FeatureExtractor(FeatureConfig(backend="auto", dinov2_model=str(tmp_path / "no-weights"), device="cpu"))
    recs = [r.getMessage() for r in caplog.records if "DINOv2" in r.getMessage()]
    assert fe.backend == "fallback" and len(recs) == 1, recs
    assert "\n" not in recs[0] and len(recs[0]) < 300 and "README" in recs[0] and "no-weights" in recs[0]
    assert "Provide them either" in fe.fallback_reason  # the full how-to stays in report.json


def test_eval_writes_montage_and_plots_in_its_report(diff_out, tmp_path):
    from plenoci_ns.scripts.eval import EvalConfig, main

    root, out, _ = diff_out
    res = main(EvalConfig(pred=[out], gt=[root / "pair" / "after" / "change"], out=tmp_path / "ev.json"))
    md = (tmp_path / "ev.md").read_text()
    name = res["scenes"][0]["name"]
    for f in ("montage.png", "per_view.png", "confusion.png"):
        p = tmp_path / "ev_figures" / name / f
        assert p.is_file() and f"ev_figures/{name}/{f}" in md
    m = cv2.imread(str(tmp_path / "ev_figures" / name / "montage.png"))
    n_views = len(res["scenes"][0]["images"])
    assert m.shape[1] >= 3 * 240 and m.shape[0] > n_views * H * 10  # three enlarged panels per view row
    assert f"mIoU {res['scenes'][0]['binary']['headline']['mIoU']:.3f}" in md


# ------------------------------------------------------------------------------------------- the viewer in a browser

#: run in the viewer's process before anything else: record (and refuse) every attempt to reach another machine
_NETWORK_GUARD = r"""
import json, os, socket, sys
_log = os.environ["PLENOCI_NET_LOG"]
_LOCAL = {"127.0.0.1", "::1", "localhost", "0.0.0.0", None, ""}
def _note(what):
    with open(_log, "a") as fh:
        fh.write(json.dumps(what) + "\n")
_gai = socket.getaddrinfo
def _getaddrinfo(host, *a, **k):
    if host not in _LOCAL:
        _note(["getaddrinfo", str(host)])
        raise socket.gaierror(f"network blocked by the test: {host}")
    return _gai(host, *a, **k)
socket.getaddrinfo = _getaddrinfo
_connect = socket.socket.connect
def _sock_connect(self, addr):
    if isinstance(addr, tuple) and addr[0] not in _LOCAL:
        _note(["connect", str(addr)])
        raise OSError("network blocked by the test")
    return _connect(self, addr)
socket.socket.connect = _sock_connect
from plenoci_ns.scripts.view import entrypoint
sys.argv = ["ns-plenoci-view", *sys.argv[1:]]
entrypoint()
"""


def _chromium():
    """Debian's chromium; installed here with apt-get when missing (the Makefile's install does the same)."""
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None and shutil.which("apt-get") and hasattr(os, "geteuid") and os.geteuid() == 0:
        subprocess.run(["apt-get", "install", "-y", "-q", "--no-install-recommends", "chromium"], capture_output=True,
                       timeout=900)
        exe = shutil.which("chromium")
    return exe


def _free_port():
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait(pred, timeout, what, proc=None):
    import time

    t0 = time.time()
    while time.time() - t0 < timeout:
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"{what}: process exited with {proc.returncode}")
        try:
            v = pred()
            if v:
                return v
        except OSError:
            pass
        time.sleep(0.5)
    raise AssertionError(f"{what}: not ready after {timeout} s")


@pytest.mark.slow
def test_viewer_offers_change_outputs_and_an_image_arrives_in_chromium(diff_out, tmp_path):
    import base64
    import time
    import urllib.request

    from websockets.sync.client import connect

    exe = _chromium()
    if exe is None:
        pytest.skip("Debian's chromium is not installed and could not be installed with apt-get (not root, no "
                    "apt-get, or no package source): `apt-get install chromium` enables this test")
    _, out, _ = diff_out
    port, cdp_port = _free_port(), _free_port()
    net_log = tmp_path / "net.jsonl"
    env = dict(os.environ, PYTHONPATH=str(REPO), OMP_NUM_THREADS="2", PLENOCI_NET_LOG=str(net_log))
    viewer_log = open(tmp_path / "viewer.log", "w")
    viewer = subprocess.Popen([sys.executable, "-c", _NETWORK_GUARD, str(out), "--host", "127.0.0.1", "--port",
                               str(port)], cwd=tmp_path, env=env, stdout=viewer_log, stderr=subprocess.STDOUT)
    browser = None
    try:
        _wait(lambda: urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=2).status == 200, 400,
              "ns-plenoci-view", viewer)
        browser = subprocess.Popen([exe, "--headless=new", "--no-sandbox", "--disable-dev-shm-usage",
                                    "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--window-size=800,600",
                                    f"--remote-debugging-port={cdp_port}", f"--user-data-dir={tmp_path / 'chrome'}",
                                    "about:blank"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        pages = _wait(lambda: [p for p in json.loads(urllib.request.urlopen(
            f"http://127.0.0.1:{cdp_port}/json/list", timeout=2).read()) if p.get("type") == "page"], 60,
            "chromium", browser)
        seen = b""
        got_image = False
        with connect(pages[0]["webSocketDebuggerUrl"], max_size=None) as ws:
            for i, m in enumerate(["Network.enable", "Page.enable"]):
                ws.send(json.dumps({"id": i + 1, "method": m}))
            # viser's client talks to the server from a web worker: attach to workers to see their websocket
            ws.send(json.dumps({"id": 3, "method": "Target.setAutoAttach",
                                "params": {"autoAttach": True, "waitForDebuggerOnStart": False, "flatten": True}}))
            ws.send(json.dumps({"id": 9, "method": "Page.navigate", "params": {"url": f"http://127.0.0.1:{port}/"}}))
            t0 = time.time()
            while time.time() - t0 < 300:
                try:
                    ev = json.loads(ws.recv(timeout=5))
                except TimeoutError:
                    continue
                if ev.get("method") == "Target.attachedToTarget":
                    ws.send(json.dumps({"sessionId": ev["params"]["sessionId"], "id": 100, "method": "Network.enable"}))
                if ev.get("method") != "Network.webSocketFrameReceived":
                    continue
                r = ev["params"]["response"]
                data = base64.b64decode(r["payloadData"]) if r.get("opcode") == 2 else r["payloadData"].encode()
                seen += data
                # viser's BackgroundImageMessage (msgpack): media_type image/jpeg, rgb_bytes = a JPEG of the render
                got_image |= b"media_type" in data and b"rgb_bytes" in data and b"\xff\xd8\xff" in data
                if got_image and all(k in seen for k in (b"change_overlay", b"before_rgb")):
                    break
        assert b"Output type" in seen, "the viewer's control panel did not arrive"
        for k in (b"change", b"change_overlay", b"before_rgb"):
            assert k in seen, f"output {k!r} is not offered in the viewer's Output type"
        assert got_image, "no rendered image reached the browser"
    finally:
        for p in (browser, viewer):
            if p is not None:
                p.terminate()
                try:
                    p.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    p.kill()
        viewer_log.close()
    attempts = net_log.read_text().splitlines() if net_log.exists() else []
    assert attempts == [], f"the viewer tried to reach the network at start: {attempts}"


def test_eval_diagnose_folder_refused_before_scoring(tmp_path, monkeypatch):
    # ns-plenoci-eval --diagnose: an existing diagnosis folder, or one that would hold the --out report, is refused
    # before evaluate() runs (the scoring and its figures must not be done and then thrown away)
    import plenoci_ns.scripts.eval as ev

    def must_not_run(*a, **k):
        raise AssertionError("evaluate ran before the diagnosis folder was checked")

    monkeypatch.setattr(ev, "evaluate", must_not_run)
    pred, gt = tmp_path / "pred", tmp_path / "gt"
    pred.mkdir()
    gt.mkdir()
    (pred / "diagnosis").mkdir()
    cases = [(dict(), "exists: pass --overwrite-diagnosis"),
             (dict(diagnose_dir=tmp_path / "d", out=tmp_path / "d" / "eval.json"), "lies inside the diagnosis folder")]
    for extra, msg in cases:
        with pytest.raises(SystemExit):
            ev.main(ev.EvalConfig(pred=[pred], gt=[gt], diagnose=True, **extra))
    # the messages themselves
    for extra, msg in cases:
        with pytest.raises(EvalError, match=msg):
            ev._check_diagnosis_dirs(ev.EvalConfig(pred=[pred], gt=[gt], diagnose=True, **extra), [(pred, gt)])
    ev._check_diagnosis_dirs(ev.EvalConfig(pred=[pred], gt=[gt], diagnose=True, overwrite_diagnosis=True), [(pred, gt)])
