"""tools/pack_runs.py: the capture paths of another machine are rewritten in a run's config.yml, where nerfstudio
stores a path as one YAML list item per part (a plain text replacement misses those)."""

from __future__ import annotations

import sys
from pathlib import Path

import yaml

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
from pack_runs import _replace_paths  # noqa: E402


def test_replace_paths_rewrites_yaml_path_parts_and_plain_text():
    cfg = {"data": Path("/tmp/suite/s/calib/p/before"), "nested": {"out": Path("/tmp/suite_runs/runs")},
           "other": Path("/tmp/suitex/keep")}
    text = yaml.dump(cfg) + '\n{"capture": "/tmp/suite/s/calib/p/before"}\n'
    new = _replace_paths(text, [("/tmp/suite", "/work/wt")])
    back = yaml.load(new.split("\n{")[0], Loader=yaml.Loader)
    assert back["data"] == Path("/work/wt/s/calib/p/before")
    assert back["nested"]["out"] == Path("/tmp/suite_runs/runs")  # another folder that only shares the prefix
    assert back["other"] == Path("/tmp/suitex/keep")
    assert '"/work/wt/s/calib/p/before"' in new
