"""The randomized benchmark suite (ns-plenoci-synth --suite): spec determinism, disjoint splits, coverage, rendering
tiny pairs into the layout with ground truth, and the suite validation's errors."""

import json
import math
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from plenoci_ns.data import synth_scenes as S
from plenoci_ns.data import synth_suite as U
from plenoci_ns.data.scene_pair import make_transforms, write_change_mask, write_transforms
from plenoci_ns.data.suite import SuiteError, load_instance_record, validate_suite

SEED = U.DEFAULT_SUITE_SEED


# --------------------------------------------------------------------------------------------------------------
# Specs (no rendering)
# --------------------------------------------------------------------------------------------------------------


def test_specs_are_deterministic_for_a_seed():
    a = [U.spec_json(s) for sp in U.SPLITS for s in U.split_specs(SEED, sp, 12)]
    b = [U.spec_json(s) for sp in U.SPLITS for s in U.split_specs(SEED, sp, 12)]
    assert a == b
    # a pair does not depend on how many pairs the suite has
    assert [U.spec_json(s) for s in U.split_specs(SEED, "test", 3)] == b[12:15]
    # another seed gives other scenes (every pair differs)
    c = [U.spec_json(s) for sp in U.SPLITS for s in U.split_specs(SEED + 1, sp, 12)]
    assert all(x != y for x, y in zip(a, c))
    # a rejected scene's resample differs from attempt 0
    assert U.spec_json(U.suite_pair(SEED, "calib", 0, attempt=1)) != a[0]


def test_the_fixed_splits_of_the_project_suite_do_not_move():
    """The seed-2026 calib and test splits are the benchmark every figure of BENCHMARKS.md is measured on: a change
    of the generator that redraws any of their 48 pairs must be seen (and the splits re-rendered and re-scored), so
    their specs are pinned by one digest. Also checked against the rendered manifests on 2026-12-25: the 12 test and
    24 calib pairs on disk carry exactly these spec digests."""
    import hashlib

    h = hashlib.sha256()
    for sp in U.SPLITS:
        for s in U.split_specs(SEED, sp, 24):
            h.update(U.spec_digest(s).encode())
    assert h.hexdigest()[:16] == "d6feeb8dae032ca7"


def test_a_room_that_cannot_hold_its_change_is_resampled(tmp_path, monkeypatch):
    """Seed 2041's calib/9 (``multi``) samples, at attempt 0, a room where its changes come out of one kind only. That
    is a rejection like the ray-cast pre-check's: the generator samples the next attempt instead of stopping the whole
    suite (as it did until 2026-12-25)."""
    with pytest.raises(U.SampleRejected, match="multi"):
        U.suite_pair(2041, "calib", 9)
    attempt, spec = U.first_pair(2041, "calib", 9)
    assert attempt >= 1 and {c.kind for c in spec.changes} == {"geometric", "appearance"}
    assert U.spec_json(U.split_specs(2041, "calib", 10)[9]) == U.spec_json(spec)
    # generate_suite takes that attempt too (rendering and the manifest entry replaced: its attempt loop is tested)
    monkeypatch.setattr(U, "require_mitsuba", lambda: None)
    monkeypatch.setattr(U, "generate_pair", lambda spec, st, out, progress=None: {"fake": True})
    monkeypatch.setattr(U, "_entry", lambda spec, sp, i, att, info: {"name": spec.name, "attempt": att})
    logs = []
    man = U.generate_suite(tmp_path / "s", 2041, {"calib": 10}, log=logs.append)
    assert man["splits"]["calib"]["pairs"][9]["attempt"] == attempt
    assert any("calib_09" in m and "rejected when sampled" in m for m in logs)


def _metal_repaints(spec) -> list:
    """(old metal, new metal) of every metal repaint of a pair spec."""
    return [(c.detail["before"]["metal"], c.detail["after"]["metal"]) for c in spec.changes
            if c.op == "repaint" and c.detail["before"]["kind"] == "roughconductor"]


def test_a_metal_repaint_never_swaps_look_alike_metals():
    """Aluminium and silver render within 0.047 of each other (``LOOKALIKE_METALS``): a repaint between them is a
    change that no method can see, so the generator never draws one. The other metals choose from the same list as
    before, so their repaints (and every other pair) draw as they always did."""
    assert U.repaint_metals("Cu") == ["Au", "Al", "Ag", "Cr"] and U.repaint_metals("Cr") == ["Cu", "Au", "Al", "Ag"]
    assert U.repaint_metals("Al") == ["Cu", "Au", "Cr"] and U.repaint_metals("Ag") == ["Cu", "Au", "Cr"]
    swaps = []
    for seed in range(2026, 2041):
        for sp in U.SPLITS:
            for s in U.split_specs(seed, sp, 16):
                swaps += _metal_repaints(s)
    assert len(swaps) >= 10 and any(a in ("Al", "Ag") for a, _ in swaps)  # the draw reaches both rules
    assert not [w for w in swaps if frozenset(w) in U.LOOKALIKE_METALS]
    # the two calib pairs rendered before the rule (seed 2032 calib_03, seed 2037 calib_05) are redrawn
    for seed, i in ((2032, 3), (2037, 5)):
        metals = _metal_repaints(U.suite_pair(seed, "calib", i))
        assert metals and not [w for w in metals if frozenset(w) in U.LOOKALIKE_METALS]


def test_look_alike_metals_are_what_mitsuba_renders():
    """``LOOKALIKE_METALS`` against the renderer: a GGX sphere (alpha 0.1) of each metal under a uniform white sky, in
    the suite's Mitsuba variant. The look-alike pairs differ by under 0.1 in every linear RGB channel of the sphere's
    mean colour, every other pair by more (measured 2026-12-25: Al / Ag 0.047, the next closest Cu / Au 0.18)."""
    mi = pytest.importorskip("mitsuba")
    from plenoci_ns.data.synth import VARIANT

    mi.set_variant(VARIANT)
    colour = {}
    for metal in U.METALS:
        scene = mi.load_dict({
            "type": "scene", "integrator": {"type": "path", "max_depth": 3},
            "sensor": {"type": "perspective", "fov": 30,
                       "to_world": mi.ScalarTransform4f().look_at(origin=[0, 0, 4], target=[0, 0, 0], up=[0, 1, 0]),
                       "film": {"type": "hdrfilm", "width": 16, "height": 16, "rfilter": {"type": "box"}},
                       "sampler": {"type": "independent", "sample_count": 16}},
            "sky": {"type": "constant", "radiance": {"type": "rgb", "value": [1.0, 1.0, 1.0]}},
            "ball": {"type": "sphere", "radius": 0.8,
                     "bsdf": {"type": "roughconductor", "material": metal, "distribution": "ggx", "alpha": 0.1}}})
        img = np.array(mi.render(scene, seed=0))[..., :3]
        colour[metal] = img[5:11, 5:11].reshape(-1, 3).mean(0)  # the sphere's centre
    for i, a in enumerate(U.METALS):
        for b in U.METALS[i + 1:]:
            d = float(np.abs(colour[a] - colour[b]).max())
            assert (d < 0.1) == (frozenset({a, b}) in U.LOOKALIKE_METALS), (a, b, d)


def _layout_key(state: S.SceneState) -> tuple:
    return tuple(sorted((o.shape, o.position, o.size) for o in state.objects))


def test_splits_are_disjoint_by_construction():
    cal, tst = U.split_specs(SEED, "calib", 12), U.split_specs(SEED, "test", 12)
    assert not {s.name for s in cal} & {s.name for s in tst}
    assert not {s.seed for s in cal} & {s.seed for s in tst}  # pair seeds: textures, sky, render noise
    assert not {_layout_key(s.before) for s in cal} & {_layout_key(s.before) for s in tst}
    # the streams themselves: same entropy, different spawn keys -> different states
    st = {tuple(U.stream(SEED, sp, i).generate_state(4)) for sp in U.SPLITS for i in range(12)}
    assert len(st) == 24
    with pytest.raises(ValueError, match="unknown split"):
        U.stream(SEED, "train", 0)


def _overlap(a: S.SceneObject, b: S.SceneObject) -> bool:
    return a.base_z == b.base_z and math.dist(a.position, b.position) < a.footprint_radius + b.footprint_radius


@pytest.mark.parametrize("split", U.SPLITS)
def test_a_split_covers_every_change_type_nuisance_material_and_shape(split):
    specs = U.split_specs(SEED, split, 12)
    assert {s.change_type for s in specs} == {ct for ct, _ in U.SCHEDULE} == set(U.CHANGE_TYPES) - {"dense"}
    assert {n for s in specs for n in s.nuisances} == set(U.NUISANCES)
    objs = [o for s in specs for o in s.before.objects]
    assert {o.category.split(", ")[1] for o in objs} == set(U.MATERIALS)
    assert {o.category.split(", ")[0] for o in objs} == set(U.SHAPES)
    assert {o.material.kind for o in objs} >= {"diffuse", "roughplastic", "plastic", "roughconductor", "dielectric"}
    assert any(o.material.texture for o in objs)
    assert any(s.before.room.platform() is not None for s in specs)
    assert any(o.base_z > 0 for o in objs)  # some objects stand on a platform
    for s in specs:
        assert len(s.before.objects) >= 4
        assert any(("thin" in o.category) or ("flat" in o.category) for o in s.before.objects)
        for st in (s.before, s.after):
            ids = [o.instance_id for o in st.objects]
            assert len(set(ids)) == len(ids) and min(ids) >= S.FIRST_OBJECT_ID
            for i, a in enumerate(st.objects):
                for b in st.objects[i + 1:]:
                    assert not _overlap(a, b), (s.name, a.name, b.name)


def test_dense_schedule_changes_most_objects_and_leaves_the_standard_suite_alone():
    dense = U.split_specs(SEED, "calib", 8, schedule="dense")
    assert [U.spec_json(s) for s in dense] == [U.spec_json(s) for s in U.split_specs(SEED, "calib", 8, "dense")]
    assert {s.change_type for s in dense} == {"dense"}
    assert {n for s in dense for n in s.nuisances} == set(U.NUISANCES)
    for s in dense:
        assert s.name.endswith("_dense")
        assert len(s.changes) >= max(3, math.ceil(U.DENSE_MIN_SHARE * len(s.before.objects)))
        assert {c.kind for c in s.changes} == {"geometric", "appearance"}
        assert len({c.instance_id for c in s.changes}) == len(s.changes)  # one change per object
    # the standard schedule's pairs are what they were (the default argument and the name agree)
    assert [U.spec_json(s) for s in U.split_specs(SEED, "calib", 12)] == \
        [U.spec_json(s) for s in U.split_specs(SEED, "calib", 12, schedule="standard")]
    with pytest.raises(ValueError, match="unknown schedule"):
        U.suite_pair(SEED, "calib", 0, schedule="sparse")


def test_appearance_schedule_changes_one_object_in_appearance_only():
    specs = U.split_specs(SEED, "calib", 8, schedule="appearance")
    assert [s.change_type for s in specs] == [ct for ct, _ in U.APPEARANCE_SCHEDULE]
    assert {n for s in specs for n in s.nuisances} == set(U.NUISANCES)
    for s in specs:
        assert s.name.endswith("_" + s.change_type)
        if s.change_type in ("none", "relit"):
            assert s.changes == []
        else:
            assert len(s.changes) == 1 and s.changes[0].kind == "appearance" and s.changes[0].op == s.change_type
            # the changed object is in both captures, at the same place
            b = {o.instance_id: o for o in s.before.objects}
            a = {o.instance_id: o for o in s.after.objects}
            iid = s.changes[0].instance_id
            assert b[iid].position == a[iid].position and b[iid].material != a[iid].material


@pytest.mark.parametrize("schedule", ["standard", "dense", "appearance"])
def test_changes_are_what_the_labels_say(schedule):
    for sp in U.SPLITS:
        for s in U.split_specs(SEED, sp, 12, schedule=schedule):
            b = {o.instance_id: o for o in s.before.objects}
            a = {o.instance_id: o for o in s.after.objects}
            changed = {c.instance_id for c in s.changes}
            for iid in set(b) & set(a) - changed:  # unchanged objects are identical
                assert b[iid] == a[iid]
            for c in s.changes:
                if c.op == "move":
                    assert math.dist(b[c.instance_id].position, a[c.instance_id].position) >= 0.15
                    assert b[c.instance_id].material == a[c.instance_id].material
                elif c.op == "add":
                    assert c.instance_id in a and c.instance_id not in b
                elif c.op == "remove":
                    assert c.instance_id in b and c.instance_id not in a
                else:
                    assert c.kind == "appearance" and b[c.instance_id].material != a[c.instance_id].material
                    assert replace(b[c.instance_id], material=a[c.instance_id].material) == a[c.instance_id]
            if s.change_type in ("none", "relit"):
                assert not s.changes and s.before.objects == s.after.objects
            elif s.change_type in ("multi", "dense"):
                assert len(s.changes) >= 2 and {c.kind for c in s.changes} == {"geometric", "appearance"}
            else:
                assert [c.op for c in s.changes] == [s.change_type]
            assert (s.before.lighting != s.after.lighting) == ("relight" in s.nuisances)
            assert (s.after.exposure != 1.0) == ("exposure" in s.nuisances)
            ob, oa = s.orbits
            assert ob != oa
            if "trajectory" in s.nuisances:
                assert abs(oa.height - ob.height) >= 0.25 or not 0.8 <= oa.radius / ob.radius <= 1.25


# --------------------------------------------------------------------------------------------------------------
# Validation (a hand-made suite: no Mitsuba needed)
# --------------------------------------------------------------------------------------------------------------

W, H, NB, NA = 16, 12, 3, 5


def _fake_pair(root: Path, change: bool) -> None:
    import cv2

    K = {"fl_x": 14.0, "fl_y": 14.0, "cx": W / 2, "cy": H / 2, "w": W, "h": H}
    for cap, n in (("before", NB), ("after", NA)):
        frames = []
        for i in range(n):
            stem = f"frame_{i:04d}"
            (root / cap / "images").mkdir(parents=True, exist_ok=True)
            (root / cap / "instance").mkdir(parents=True, exist_ok=True)
            cv2.imwrite(str(root / cap / "images" / f"{stem}.png"), np.full((H, W, 3), 100, np.uint8))
            cv2.imwrite(str(root / cap / "instance" / f"{stem}.png"), np.ones((H, W), np.uint8))
            c2w = np.eye(4)
            c2w[:3, 3] = [i, 0, 1]
            frames.append({"file_path": f"images/{stem}.png", "transform_matrix": c2w, "instance_path": f"instance/{stem}.png"})
        test = ["images/frame_0004.png"] if cap == "after" else None
        train = [f["file_path"] for f in frames if f["file_path"] not in (test or [])] if cap == "after" else None
        write_transforms(root / cap / "transforms.json", make_transforms(K, frames, train, test))
    m = np.zeros((H, W), np.uint8)
    if change:
        m[2:5, 2:5] = 1
    write_change_mask(root / "after" / "change" / "frame_0004.png", m)
    rec = {"environment_id": 0, "background_ids": [1], "support_ids": [], "object_ids": [10], "changed_ids": [10] if change else [],
           "unchanged_object_ids": [] if change else [10],
           "instances": {"0": {"name": "env", "role": "environment"}, "1": {"name": "ground", "role": "background"},
                         "10": {"name": "box", "role": "object", "in_before": True, "in_after": True,
                                "changes": [{"kind": "geometric", "op": "move"}] if change else []}}}
    (root / "pair.json").write_text(json.dumps({"name": root.name, "instance_record": rec}))


@pytest.fixture()
def fake_suite(tmp_path):
    root = tmp_path / "suite"
    entries = {}
    for sp in U.SPLITS:
        entries[sp] = []
        for name, change in ((f"{sp}_00_move", True), (f"{sp}_01_none", False)):
            _fake_pair(root / sp / name, change)
            entries[sp].append({"name": name, "change_type": "move" if change else "none", "nuisances": [],
                                "changes": [{"object": "box", "instance_id": 10, "kind": "geometric", "op": "move"}] if change else [],
                                "test_views": ["frame_0004"]})
    man = {"format": U.SUITE_FORMAT, "seed": 1, "render": {"width": W, "height": H, "n_before": NB, "n_after": NA},
           "splits": {sp: {"pairs": e} for sp, e in entries.items()}}
    (root / "suite.json").write_text(json.dumps(man))
    return root


def test_valid_suite_passes_and_lists_pairs(fake_suite):
    s = validate_suite(fake_suite)
    assert [p.name for p in s.pairs("test")] == ["test_00_move", "test_01_none"]
    assert [p.change_type for p in s.pairs()] == ["move", "none", "move", "none"]
    validate_suite(fake_suite, "calib")
    rec = load_instance_record(fake_suite / "calib" / "calib_00_move")
    assert rec.object_ids == (10,) and rec.changes == {10: (("geometric", "move"),)} and rec.non_object_ids == (0, 1)


def test_missing_pair_is_named(fake_suite):
    shutil.rmtree(fake_suite / "test" / "test_01_none")
    with pytest.raises(SuiteError, match=r"pair test/test_01_none: missing"):
        validate_suite(fake_suite)
    validate_suite(fake_suite, "calib")  # the other split is still fine


def test_pair_without_ground_truth_is_named(fake_suite):
    (fake_suite / "calib" / "calib_00_move" / "after" / "change" / "frame_0004.png").unlink()
    with pytest.raises(SuiteError, match=r"pair calib/calib_00_move: no ground truth: change mask after/change/frame_0004.png"):
        validate_suite(fake_suite)


def test_missing_instance_maps_and_record_are_named(fake_suite):
    (fake_suite / "test" / "test_00_move" / "before" / "instance" / "frame_0001.png").unlink()
    with pytest.raises(SuiteError, match=r"pair test/test_00_move: before/instance/frame_0001.png not found"):
        validate_suite(fake_suite)
    pj = fake_suite / "calib" / "calib_01_none" / "pair.json"
    pj.write_text(json.dumps({"name": "calib_01_none"}))
    with pytest.raises(SuiteError, match=r"pair calib/calib_01_none: pair.json has no 'instance_record'"):
        validate_suite(fake_suite, "calib")


def test_mismatched_resolution_is_named(fake_suite):
    import cv2

    cv2.imwrite(str(fake_suite / "test" / "test_01_none" / "before" / "images" / "frame_0002.png"), np.zeros((H, W + 4, 3), np.uint8))
    with pytest.raises(SuiteError, match=r"pair test/test_01_none: mismatched resolution: before/images/frame_0002.png is 20x12"):
        validate_suite(fake_suite)
    t = fake_suite / "calib" / "calib_00_move" / "after" / "transforms.json"
    meta = json.loads(t.read_text())
    meta["w"] = W * 2
    t.write_text(json.dumps(meta))
    with pytest.raises(SuiteError, match=r"pair calib/calib_00_move: mismatched resolution: after/transforms.json says 32x12"):
        validate_suite(fake_suite, "calib")
    write_change_mask(fake_suite / "test" / "test_00_move" / "after" / "change" / "frame_0004.png", np.zeros((H + 1, W), np.uint8))
    with pytest.raises(SuiteError, match=r"pair test/test_00_move: mismatched resolution: change mask"):
        validate_suite(fake_suite, "test")


def test_mismatched_frames_are_named(fake_suite):
    t = fake_suite / "test" / "test_00_move" / "before" / "transforms.json"
    meta = json.loads(t.read_text())
    meta["frames"] = meta["frames"][:-1]
    t.write_text(json.dumps(meta))
    with pytest.raises(SuiteError, match=r"pair test/test_00_move: mismatched frames: before/transforms.json has 2 frames, suite.json says 3"):
        validate_suite(fake_suite)
    t = fake_suite / "calib" / "calib_01_none" / "after" / "transforms.json"
    meta = json.loads(t.read_text())
    meta["test_filenames"] = ["images/frame_0003.png"]
    meta["train_filenames"] = [f["file_path"] for f in meta["frames"] if f["file_path"] != "images/frame_0003.png"]
    t.write_text(json.dumps(meta))
    with pytest.raises(SuiteError, match=r"pair calib/calib_01_none: mismatched frames: after/ test views"):
        validate_suite(fake_suite, "calib")
    (fake_suite / "calib" / "calib_00_move" / "before" / "images" / "frame_0000.png").unlink()
    with pytest.raises(SuiteError, match=r"pair calib/calib_00_move: .*frame image images/frame_0000.png not found"):
        validate_suite(fake_suite, "calib")


def test_manifest_problems(fake_suite, tmp_path):
    shutil.copytree(fake_suite / "calib" / "calib_00_move", fake_suite / "calib" / "calib_07_stray")
    with pytest.raises(SuiteError, match=r"pair calib/calib_07_stray: folder not listed in suite.json"):
        validate_suite(fake_suite)
    with pytest.raises(SuiteError, match=r"no suite.json .*--resume"):
        validate_suite(tmp_path)
    with pytest.raises(SuiteError, match="unknown split 'train'"):
        validate_suite(fake_suite, "train")


def test_score_pairs_validates_before_training(fake_suite, tmp_path, monkeypatch):
    """The benchmark's suite mode stops with the validation's one-line error before it trains anything."""
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    import score_pairs

    trained = []
    monkeypatch.setattr(score_pairs, "train", lambda *a, **k: trained.append(a))
    shutil.rmtree(fake_suite / "test" / "test_00_move" / "after" / "change")
    with pytest.raises(SystemExit, match=r"pair test/test_00_move: no ground truth"):
        score_pairs.main(["--suite", str(fake_suite), "--split", "both", "--out", str(tmp_path / "o")])
    assert trained == []


def test_score_pairs_report_folder_is_named_like_its_diffs():
    """Without --report the scores go to <out>/report; a rescore (--reuse-runs, a preset, --*-set) gets its own
    folder, named as its diffs' folder, so it never writes over the first run's report."""
    import argparse
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    import score_pairs

    a = argparse.Namespace(reuse_runs=False, thresholds=None, plenoci_set={}, evidence_set={}, feature_set={})
    assert score_pairs._variant_dir(a, "report") == "report" and score_pairs._variant_dir(a, "diff") == "diff"
    b = argparse.Namespace(reuse_runs=True, thresholds=Path("/x/cal.yaml"), plenoci_set={"tau2": 0.25},
                           evidence_set={}, feature_set={})
    assert score_pairs._variant_dir(b, "report") == "report_reused_cal_tau2-0.25"
    assert score_pairs._variant_dir(b, "diff") == "diff_reused_cal_tau2-0.25"
    # two subsets of one split under one --out: two reports (the second overwrote the first's before), one diffs folder
    h1, h2 = (argparse.Namespace(**vars(a), only=only, max_pairs=None) for only in (["calib_00"], ["calib_01"]))
    r1, r2 = score_pairs._variant_dir(h1, "report"), score_pairs._variant_dir(h2, "report")
    assert r1.startswith("report_only-") and r2.startswith("report_only-") and r1 != r2
    assert score_pairs._variant_dir(h1, "diff") == score_pairs._variant_dir(h2, "diff") == "diff"
    assert score_pairs._variant_dir(argparse.Namespace(**vars(a), only=None, max_pairs=None), "report") == "report"


# --------------------------------------------------------------------------------------------------------------
# Rendering tiny pairs (Mitsuba)
# --------------------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def tiny_suite(tmp_path_factory):
    synth = pytest.importorskip("plenoci_ns.data.synth")
    try:
        synth.require_mitsuba()
    except synth.MitsubaUnavailable as e:
        pytest.skip(f"Mitsuba unavailable: {e}")
    root = tmp_path_factory.mktemp("suite") / "s"
    st = synth.RenderSettings(width=32, height=24, spp=4, max_depth=3, n_before=4, n_after=10)
    man = U.generate_suite(root, SEED, {"calib": 2, "test": 1}, st, log=lambda m: None)
    return root, man, st


def test_tiny_suite_renders_into_the_layout_with_ground_truth(tiny_suite):
    import cv2

    from plenoci_ns.data.scene_pair import read_change_mask
    from plenoci_ns.data.suite import instance_maps

    root, man, st = tiny_suite
    suite = validate_suite(root)
    assert [p.name for p in suite.pairs()] == ["calib_00_move", "calib_01_add", "test_00_move"]
    assert man["seed"] == SEED and man["splits"]["calib"]["n_pairs"] == 2
    for p in suite.pairs():
        e = p.entry
        spec = U.suite_pair(SEED, p.split, e["index"], e["attempt"])
        assert e["spec_digest"] == U.spec_digest(spec)  # the manifest records the spec that was rendered
        assert e["objects"] and all(o["id"] >= S.FIRST_OBJECT_ID for o in e["objects"])
        rec = load_instance_record(p.path)
        allowed = {"before": set(rec.non_object_ids) | rec.in_before, "after": set(rec.non_object_ids) | rec.in_after}
        seen = {"before": set(), "after": set()}
        for cap in ("before", "after"):
            for stem, c2w, m in instance_maps(p.path, cap):
                assert m.shape == (st.height, st.width)
                seen[cap] |= set(np.unique(m).tolist())
        for cap in seen:
            assert seen[cap] <= allowed[cap], (p.name, cap, seen[cap] - allowed[cap])
            assert S.GROUND_ID in seen[cap] and seen[cap] & set(rec.object_ids)
        # objects keep their ids: an unchanged object is seen in both captures under the same id
        unchanged = set(rec.object_ids) - set(rec.changes)
        assert unchanged & seen["before"] & seen["after"]
        changed_px = 0
        for stem in e["test_views"]:
            gt = read_change_mask(p.path / "after" / "change" / f"{stem}.png")
            inst = cv2.imread(str(p.path / "after" / "instance" / f"{stem}.png"), cv2.IMREAD_UNCHANGED)
            assert gt.shape == (st.height, st.width)
            changed_px += int(np.isin(gt, (1, 2)).sum())
            # labelled geometric pixels are the changed object now, or what is now where it was
            cid = [c["instance_id"] for c in e["changes"]]
            if e["change_type"] == "add":
                assert (np.isin(inst[gt == 1], cid)).all()
        assert changed_px > 0
        info = json.loads((p.path / "pair.json").read_text())
        assert info["suite"]["split"] == p.split and info["change_type"] == e["change_type"]


def test_tiny_suite_refuses_overwrite_and_resumes(tiny_suite, tmp_path):
    synth = pytest.importorskip("plenoci_ns.data.synth")
    root, man, st = tiny_suite
    with pytest.raises(FileExistsError, match="--overwrite"):
        U.generate_suite(root, SEED, {"calib": 2, "test": 1}, st)
    copy = tmp_path / "s"
    shutil.copytree(root, copy)
    (copy / "suite.json").unlink()  # as if interrupted after the calib pairs
    shutil.rmtree(copy / "test")
    kept = (copy / "calib" / "calib_00_move" / "after" / "images" / "frame_0000.png").stat().st_mtime_ns
    man2 = U.generate_suite(copy, SEED, {"calib": 2, "test": 1}, st, resume=True, log=lambda m: None)
    assert (copy / "calib" / "calib_00_move" / "after" / "images" / "frame_0000.png").stat().st_mtime_ns == kept
    assert [e["spec_digest"] for sp in U.SPLITS for e in man2["splits"][sp]["pairs"]] == \
        [e["spec_digest"] for sp in U.SPLITS for e in man["splits"][sp]["pairs"]]
    validate_suite(copy)
    # same seed, re-rendered: same files up to Mitsuba's ~1/255 non-determinism
    import cv2

    a = cv2.imread(str(root / "test" / "test_00_move" / "after" / "images" / "frame_0003.png")).astype(int)
    b = cv2.imread(str(copy / "test" / "test_00_move" / "after" / "images" / "frame_0003.png")).astype(int)
    assert np.abs(a - b).max() <= 3 and np.abs(a - b).mean() < 0.1
    for name in ("change/frame_0004.png", "instance/frame_0004.png"):
        assert (cv2.imread(str(root / "test" / "test_00_move" / "after" / name), cv2.IMREAD_UNCHANGED)
                == cv2.imread(str(copy / "test" / "test_00_move" / "after" / name), cv2.IMREAD_UNCHANGED)).all()
    assert synth is not None


def test_cli_suite_options_are_checked(tmp_path):
    import tyro

    from plenoci_ns.scripts.synth import SynthConfig, main

    with pytest.raises(SystemExit, match="does not apply with --suite"):
        main(tyro.cli(SynthConfig, args=["--suite", "--output-dir", str(tmp_path / "x"), "--pairs", "nochange"]))
    with pytest.raises(SystemExit, match="not both 0"):
        main(tyro.cli(SynthConfig, args=["--suite", "--output-dir", str(tmp_path / "x"), "--n-calib", "0", "--n-test", "0"]))
    with pytest.raises(SystemExit, match="--resume, --add-points and --schedule apply to --suite only"):
        main(tyro.cli(SynthConfig, args=["--output-dir", str(tmp_path / "x"), "--resume"]))
    with pytest.raises(SystemExit, match="--schedule apply to --suite only"):
        main(tyro.cli(SynthConfig, args=["--output-dir", str(tmp_path / "x"), "--schedule", "dense"]))
    assert not (tmp_path / "x").exists()


def test_score_pairs_suite_tables_put_splits_side_by_side():
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    import score_pairs

    def row(sp, name, ct, nu, p, a, b, key):
        kind = "no-change" if key == "fpr_pct" else "change"
        return {"split": sp, "pair": name, "change_type": ct, "nuisances": nu, "changes": [], "train_s": 1.0,
                "plenoci": {"kind": kind, key: p, "balanced_accuracy": 1.0 if kind == "change" else None},
                "pairwise2d": {"kind": kind, key: a}, "primitive": {"kind": kind, key: b}}

    rows = [row("calib", "c0", "move", [], 0.6, 0.4, 0.2, "mIoU"), row("calib", "c1", "move", ["relight"], 0.8, 0.2, 0.0, "mIoU"),
            row("test", "t0", "move", [], 0.5, 0.5, 0.5, "mIoU"), row("test", "t1", "none", ["exposure"], 0.02, 1.5, 0.3, "fpr_pct")]
    md, summ = score_pairs.suite_tables(rows, ["calib", "test"])
    assert summ["move"]["calib"]["plenoci"]["mIoU"] == pytest.approx(0.7) and summ["move"]["calib"]["plenoci"]["n"] == 2
    assert summ["move"]["test"]["pairwise2d"]["mIoU"] == pytest.approx(0.5)
    assert summ["none"]["test"]["primitive"]["fpr_pct"] == pytest.approx(0.3) and summ["none"]["calib"]["plenoci"]["n"] == 0
    assert summ["change pairs with relight"]["calib"]["plenoci"]["mIoU"] == pytest.approx(0.8)
    assert "| move | mIoU | 2 | 0.700 | 0.300 | 0.100 | 1 | 0.500 | 0.500 | 0.500 |" in md
    assert "| none | FPR % | 0 | - | - | - | 1 | 0.0200 | 1.5000 | 0.3000 |" in md
    assert "| repaint |" not in md  # no pair of that type in either split: no row


def test_points_added_afterwards_lie_on_the_scene(tiny_suite, tmp_path):
    from plenoci_ns.data.colmap_utils import read_ply_xyz
    from plenoci_ns.data.scene_pair import load_transforms

    root, man, st = tiny_suite
    copy = tmp_path / "s"
    shutil.copytree(root, copy)
    man2 = U.add_suite_points(copy, 300, log=lambda m: None)
    assert man2["render"]["points"] == 300 and "added after rendering" in man2["points"]
    validate_suite(copy)
    for p in validate_suite(copy).pairs():
        for cap in ("before", "after"):
            meta = load_transforms(p.path / cap)
            xyz = read_ply_xyz(p.path / cap / meta["ply_file_path"])
            assert len(xyz) == 300
            assert (xyz[:, 2] > -2e-3).all() and np.abs(xyz[:, :2]).max() <= S.GROUND_HALF_SIZE + 1e-3  # on the scene, above the floor
            assert (np.abs(xyz[:, 2]) < 2e-3).mean() > 0.2  # many on the floor (z = 0)
    with pytest.raises(FileExistsError, match="already has ply_file_path"):
        U.add_suite_points(copy, 300, log=lambda m: None)


def test_a_split_generated_empty_on_purpose_validates(fake_suite):
    # `ns-plenoci-synth --suite --n-test 0` (extra calibration pairs only) declares the split with n_pairs 0
    shutil.rmtree(fake_suite / "test")
    man = json.loads((fake_suite / "suite.json").read_text())
    man["splits"]["test"] = {"n_pairs": 0, "pairs": []}
    (fake_suite / "suite.json").write_text(json.dumps(man))
    assert [p.name for p in validate_suite(fake_suite).pairs()] == ["calib_00_move", "calib_01_none"]
    # a split that should hold pairs but lists none is still an error
    man["splits"]["test"] = {"n_pairs": 2, "pairs": []}
    (fake_suite / "suite.json").write_text(json.dumps(man))
    with pytest.raises(SuiteError, match="split 'test' lists no pairs"):
        validate_suite(fake_suite)


def test_suite_archive_packs_a_valid_sub_suite_and_refuses_bad_input(fake_suite, tmp_path):
    """tools/suite_archive.py: some pairs of one split as a suite of its own (the GPU calls' archives)."""
    import sys
    import tarfile

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
    import suite_archive

    out = tmp_path / "a.tgz"
    assert suite_archive.main([str(fake_suite), "--split", "test", "--only", "test_00_move", "--name", "t0",
                               "--out", str(out)]) == 0
    with tarfile.open(out) as tf:
        tf.extractall(tmp_path / "x")
    sub = validate_suite(tmp_path / "x" / "t0", "test")
    assert [p.name for p in sub.pairs("test")] == ["test_00_move"]
    man = json.loads((tmp_path / "x" / "t0" / "suite.json").read_text())
    assert man["splits"]["calib"]["pairs"] == [] and man["subset_of"]["pairs"] == ["test_00_move"]
    with pytest.raises(SystemExit, match="exists; pass --overwrite"):
        suite_archive.main([str(fake_suite), "--split", "test", "--only", "test_00_move", "--name", "t0", "--out", str(out)])
    with pytest.raises(SystemExit, match="has no pair test_09_x"):
        suite_archive.main([str(fake_suite), "--split", "test", "--only", "test_09_x", "--name", "t0", "--out",
                            str(tmp_path / "b.tgz")])
    shutil.rmtree(fake_suite / "test" / "test_01_none" / "after" / "change")
    with pytest.raises(SystemExit, match=r"pair test/test_01_none: no ground truth"):
        suite_archive.main([str(fake_suite), "--split", "test", "--only", "test_00_move", "--name", "t0", "--out",
                            str(tmp_path / "c.tgz")])
    assert not (tmp_path / "b.tgz").exists() and not (tmp_path / "c.tgz").exists()
