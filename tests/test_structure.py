"""The shape of the code (issue 13): the pipeline's arrows point one way, shared pieces exist once."""

import ast
import io
import subprocess
import sys
import tokenize
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_change_does_not_import_eval():
    mods = sorted(f"plenoci_ns.change.{p.stem}" for p in (REPO / "plenoci_ns" / "change").glob("*.py")
                  if p.stem != "__init__")
    code = ("import sys\n" + "".join(f"import {m}\n" for m in mods) +
            "bad = sorted(k for k in sys.modules if k.startswith('plenoci_ns.eval'))\nprint(bad)\n")
    r = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=300,
                       env={"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin"})
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.strip().splitlines()[-1] == "[]", r.stdout
    for p in (REPO / "plenoci_ns" / "change").glob("*.py"):  # nor lazily, inside a function
        tree = ast.parse(p.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module and ("eval" in node.module.split(".")):
                raise AssertionError(f"{p.name}:{node.lineno} imports {node.module}")


def test_scoring_is_one_implementation():
    from plenoci_ns.change import scoring
    from plenoci_ns.eval import metrics

    for name in ("binary_counts", "image_metrics", "classification_metrics", "resize_nearest", "Counts"):
        assert getattr(metrics, name) is getattr(scoring, name)


def test_fixtures_come_from_the_library_not_the_demo_script():
    for folder in ("tests", "benchmarks"):
        for p in (REPO / folder).glob("*.py"):
            if p.name == Path(__file__).name:
                continue
            assert "scripts.demo import" not in p.read_text(), f"{p} takes fixtures from scripts/demo.py"


def test_shared_pieces_have_one_definition():
    import numpy as np
    import torch

    from plenoci_ns.change.detect import farthest_point_sampling as fps_views
    from plenoci_ns.render import intersect, sh, shapes
    from plenoci_ns.render.gaussians import INSTANCE_FEATURES_KEY, INSTANCE_IDS_KEY
    from plenoci_ns.sampling import farthest_point_sampling
    from plenoci_ns.splat import model, strategy

    assert strategy.quat_to_rotmat is intersect.quat_to_rotmat
    assert shapes.C0 is sh.C0 and sh.C0 == 0.5 / np.pi ** 0.5
    assert (model.INSTANCE_FEATURES_KEY, model.INSTANCE_IDS_KEY) == (INSTANCE_FEATURES_KEY, INSTANCE_IDS_KEY)
    pts = torch.tensor([[0.0, 0], [1, 0], [5, 0], [2, 0], [-3, 0]])
    assert farthest_point_sampling(pts, 3).tolist() == [0, 2, 4]
    assert fps_views(pts, 3) == [0, 2, 4] and fps_views(pts, 9) == [0, 1, 2, 3, 4]
    text = "\n".join(p.read_text() for p in (REPO / "plenoci_ns").rglob("*.py"))
    assert text.count("0.28209479") == 1, "the SH constant is defined in render/sh.py only"
    assert text.count("def quat_to_rotmat") == 1 and text.count("torch.cuda.is_available() else") == 1


def _local_imports_without_a_reason(src: str):
    """Import statements not at a module's top level (in a function, method, or a nested block) with no comment on
    their lines, on the line above, or heading the run of consecutive local imports they belong to."""
    comments = {t.start[0] for t in tokenize.generate_tokens(io.StringIO(src).readline) if t.type == tokenize.COMMENT}
    tree = ast.parse(src)
    local = sorted((n for n in ast.walk(tree) if isinstance(n, (ast.Import, ast.ImportFrom)) and n not in tree.body),
                   key=lambda n: n.lineno)
    bad, start, prev_end = [], None, None
    for n in local:
        start = start if prev_end is not None and n.lineno == prev_end + 1 else n.lineno  # a run of local imports
        prev_end = n.end_lineno
        if not any(ln in comments for ln in range(start - 1, n.end_lineno + 1)):
            bad.append((n.lineno, ast.unparse(n)))
    return bad


def test_function_body_imports_say_why():
    """An import stays inside a function only for a reason (a slow or optional dependency, an import cycle), and
    the reason is written beside it; any other import belongs at the top of its module."""
    example = "import os\n\n\ndef f():\n    import json\n    # why\n    import cv2\n    import yaml\n    import re  # why\n"
    assert _local_imports_without_a_reason(example) == [(5, "import json")]
    bad = [f"{p.relative_to(REPO)}:{ln}: {stmt}" for p in sorted((REPO / "plenoci_ns").rglob("*.py"))
           for ln, stmt in _local_imports_without_a_reason(p.read_text())]
    assert not bad, "local imports without a comment saying why (or move them to the top):\n" + "\n".join(bad)
