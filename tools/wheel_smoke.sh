#!/usr/bin/env bash
# Build the wheel, install it into a fresh virtual environment and run a smoke command from outside the checkout
# (CI: `make wheel-smoke`, called by .ci/run). Checks what an editable install hides: that configs/ and kernels/
# travel inside the package, and that nothing reads files from the source tree.
#
# The dependencies (torch, nerfstudio, ...) are reused from .venv through one .pth line in the fresh venv: installing
# them again would take ~10 minutes and test pip's resolver rather than this package. The package itself comes only
# from the wheel (installed with --no-deps --no-index), and the smoke asserts that plenoci_ns, its presets and its
# kernel sources are imported/read from inside the fresh venv, with the working directory outside the checkout.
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
"$PY" -c "import sysconfig; print(sysconfig.get_paths()['purelib'])" \
  > "$("$V" -c "import sysconfig; print(sysconfig.get_paths()['purelib'])")/_plenoci_smoke_deps.pth"
"$V" -m pip install -q --no-deps --no-index "$OUT"/dist/plenoci_ns-*.whl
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
PY
"$OUT/venv/bin/ns-plenoci-diff" --help > "$WORK/help.txt"
grep -q -- "--allow-swapped" "$WORK/help.txt"
echo "[wheel-smoke] ok: wheel $(basename "$OUT"/dist/*.whl) in a fresh venv, $(( $(date +%s) - t0 )) s"
