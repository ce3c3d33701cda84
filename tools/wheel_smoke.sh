#!/usr/bin/env bash
# Build the wheel, install it into a fresh virtual environment and run a smoke command from outside the checkout
# (CI: `make wheel-smoke`, called by .ci/run). Checks what an editable install hides: that configs/ and kernels/
# travel inside the package, that the wheel's declared dependencies install and import, and that nothing reads files
# from the source tree.
#
# The fresh venv gets the wheel the way a user installs it: `pip install <wheel>` with its dependencies resolved by
# pip (nerfstudio 1.1.5, torch, ...; pip's cache makes this a few minutes after `make install`), then gsplat
# $GSPLAT_VERSION (the Makefile's) over nerfstudio's gsplat==1.4.0 pin (--no-deps, as `make install` and the README do). Nothing is shared with .venv.
# WHEEL_SMOKE_REUSE_DEPS=1 instead reuses .venv's dependencies through one .pth line (seconds; the package still
# comes only from the wheel), for quick local checks.
set -euo pipefail
cd "$(dirname "$0")/.."
REPO=$PWD
PY=${PY:-$REPO/.venv/bin/python}
OUT=$REPO/build/wheel-smoke
t0=$(date +%s)
rm -rf "$OUT" && mkdir -p "$OUT"
"$PY" -m pip wheel -q --no-deps --no-build-isolation -w "$OUT/dist" . 2> "$OUT/build.log" \
  || { cat "$OUT/build.log"; exit 1; }
"$PY" -m venv "$OUT/venv"
V=$OUT/venv/bin/python
WHL=$(ls "$OUT"/dist/plenoci_ns-*.whl)
if [ -n "${WHEEL_SMOKE_REUSE_DEPS:-}" ]; then
  echo "[wheel-smoke] WHEEL_SMOKE_REUSE_DEPS: dependencies reused from $PY's site-packages (not installed from the wheel)"
  "$PY" -c "import sysconfig; print(sysconfig.get_paths()['purelib'])" \
    > "$("$V" -c "import sysconfig; print(sysconfig.get_paths()['purelib'])")/_plenoci_smoke_deps.pth"
  "$V" -m pip install -q --no-deps --no-index "$WHL"
else
  "$V" -m pip install -q --upgrade pip > "$OUT/install.log" 2>&1
  "$V" -m pip install -q "$WHL" >> "$OUT/install.log" 2>&1 || { tail -30 "$OUT/install.log"; exit 1; }
  : "${GSPLAT_VERSION:?run it through make wheel-smoke, which passes GSPLAT_VERSION from the Makefile}"
  "$V" -m pip install -q --no-deps --force-reinstall "gsplat==$GSPLAT_VERSION" >> "$OUT/install.log" 2>&1 \
    || { tail -30 "$OUT/install.log"; exit 1; }
  echo "[wheel-smoke] wheel and its dependencies installed in $(( $(date +%s) - t0 )) s"
fi
WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT
cd "$WORK"
"$V" - <<'PY'
import sys
from pathlib import Path

import plenoci_ns
from plenoci_ns.change.run import DEFAULT_THRESHOLDS_PATH, read_thresholds
from plenoci_ns.plenoptic import default_config
from plenoci_ns.render.cuda import _SOURCES, KERNEL_DIR

venv = Path(sys.prefix).resolve()
for p in (Path(plenoci_ns.__file__), DEFAULT_THRESHOLDS_PATH, KERNEL_DIR):
    assert p.resolve().is_relative_to(venv), f"{p} is not inside the fresh venv {venv}"
th, src = read_thresholds(DEFAULT_THRESHOLDS_PATH)
assert src == "global preset", src
missing = [s for s in _SOURCES if not (KERNEL_DIR / s).is_file()]
assert not missing, f"kernel sources {missing} not in {KERNEL_DIR}"
print(f"[wheel-smoke] plenoci_ns from {Path(plenoci_ns.__file__).parent}; preset {th}; PlenoCI {default_config()}; "
      f"kernels {sorted(p.name for p in KERNEL_DIR.rglob('*') if p.is_file())}")
import os

import nerfstudio
import torch

if not os.environ.get("WHEEL_SMOKE_REUSE_DEPS"):
    for mod in (torch, nerfstudio):
        assert Path(mod.__file__).resolve().is_relative_to(venv), f"{mod.__name__} not installed in the fresh venv"
    from plenoci_ns.compat import require_gsplat

    print(f"[wheel-smoke] gsplat {require_gsplat().__version__} (3DGUT-capable, as make install checks)")
# the compiled CPU backend, built here from the kernel sources inside the installed package, against the reference
from plenoci_ns.render import Gaussians, render
from plenoci_ns.splat.synthetic import box_scene, ring_cameras

g = Gaussians(**box_scene(plane_cells=10, box_cells=3).params)
cam = ring_cameras(1, 32, 24)[0]
a = render(g, cam, derivatives=True, backend="cpu")
b = render(g, cam, derivatives=True, backend="torch")
err = max(float((a[k] - b[k]).abs().max()) for k in ("rgb", "alpha"))
rel = float((a["dL"] - b["dL"]).abs().max() / b["dL"].abs().max())  # float32: dL reaches ~50 here
assert err < 1e-4 and rel < 1e-3, f"compiled CPU backend differs from the reference: rgb/alpha {err}, dL relative {rel}"
print(f"[wheel-smoke] compiled CPU backend from the wheel's kernels vs the reference (float32): rgb/alpha max abs "
      f"{err:.1e}, dL max abs / max {rel:.1e}")
PY
"$OUT/venv/bin/ns-plenoci-diff" --help > "$WORK/help.txt"
grep -q -- "--allow-swapped" "$WORK/help.txt"
echo "[wheel-smoke] ok: wheel $(basename "$OUT"/dist/*.whl) in a fresh venv, $(( $(date +%s) - t0 )) s"
