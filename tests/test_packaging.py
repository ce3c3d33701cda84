"""The package carries its data folders (configs/, kernels/) and lists every subpackage (pyproject.toml).

The wheel itself is built, installed into a fresh venv and smoke-tested by `make wheel-smoke` (tools/wheel_smoke.sh,
run by .ci/run)."""

from pathlib import Path

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

from plenoci_ns.change.detect import DEFAULT_THRESHOLDS_PATH
from plenoci_ns.plenoptic.plenoci import DEFAULT_CONFIG_PATH
from plenoci_ns.render import cpu as cpu_backend
from plenoci_ns.render.cuda import _SOURCES, KERNEL_DIR
from plenoci_ns.resources import data_dir

REPO = Path(__file__).resolve().parents[1]


def test_pyproject_lists_every_subpackage_and_maps_the_data_folders():
    cfg = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]
    on_disk = {".".join(p.parent.relative_to(REPO).parts) for p in (REPO / "plenoci_ns").rglob("__init__.py")}
    listed = set(cfg["packages"])
    assert on_disk - listed == set(), f"add {sorted(on_disk - listed)} to [tool.setuptools] packages"
    assert cfg["package-dir"] == {"plenoci_ns.configs": "configs", "plenoci_ns.kernels": "kernels"}
    assert {"plenoci_ns.configs", "plenoci_ns.kernels"} <= listed


def test_default_paths_come_from_one_locator():
    assert data_dir("configs") == REPO / "configs" and data_dir("kernels") == REPO / "kernels"  # the checkout
    assert DEFAULT_THRESHOLDS_PATH == data_dir("configs") / "change.yaml" and DEFAULT_THRESHOLDS_PATH.is_file()
    assert DEFAULT_CONFIG_PATH == data_dir("configs") / "plenoci.yaml" and DEFAULT_CONFIG_PATH.is_file()
    assert KERNEL_DIR == data_dir("kernels") and all((KERNEL_DIR / s).is_file() for s in _SOURCES)
    # the compiled CPU backend's sources too (in a checkout both locations agree: the wheel smoke test is what
    # caught the CPU backend looking beside the package instead of inside it)
    assert cpu_backend.KERNEL_DIR == data_dir("kernels") / "cpu"
    assert all((cpu_backend.KERNEL_DIR / s).is_file() for s in cpu_backend._SOURCES + cpu_backend._HEADERS)
