"""Pack some pairs of a benchmark suite into a .tgz that tools/device_suite.sh unpacks (SUITE_TGZ, SUITE_DIR).

The device tool carries at most 64 MiB (wheels included), so a suite goes to the GPU machine in parts: each part is a
suite of its own (``suite.json`` listing only its pairs, so ``validate_suite`` and ``score_pairs.py --suite`` accept
it) under the folder name ``--name``.

    python tools/suite_archive.py /work/wt/suite160_test --split test --only test_00 test_01 ... \
        --name test160a --out .gpu_stage/test160a.tgz

The whole split is validated first (``plenoci_ns.data.suite.validate_suite``); an existing archive is kept unless
``--overwrite``.
"""
from __future__ import annotations

import argparse
import copy
import io
import json
import sys
import tarfile
from pathlib import Path

from plenoci_ns.data.suite import MANIFEST, SuiteError, validate_suite


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("suite", type=Path, help="suite folder written by ns-plenoci-synth --suite")
    ap.add_argument("--split", required=True, choices=["calib", "test"])
    ap.add_argument("--only", nargs="+", required=True, help="pair names of that split to pack")
    ap.add_argument("--name", required=True, help="folder name inside the archive (device_suite.sh's SUITE_DIR)")
    ap.add_argument("--out", type=Path, required=True, help="the .tgz to write")
    ap.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    a = ap.parse_args(argv)
    if a.out.exists() and not a.overwrite:
        raise SystemExit(f"[suite_archive] {a.out} exists; pass --overwrite to replace it")
    try:
        suite = validate_suite(a.suite, a.split)
    except SuiteError as e:
        raise SystemExit(f"[suite_archive] {e}")
    names = {p.name: p for p in suite.pairs(a.split)}
    missing = [n for n in a.only if n not in names]
    if missing:
        raise SystemExit(f"[suite_archive] suite {a.suite}: split '{a.split}' has no pair {missing[0]} "
                         f"(has: {', '.join(sorted(names))})")
    man = copy.deepcopy(suite.manifest)  # the manifest validate_suite read
    keep = set(a.only)
    for sp, entry in man["splits"].items():
        entry["pairs"] = [e for e in entry.get("pairs", []) if sp == a.split and e["name"] in keep]
        entry["n_pairs"] = len(entry["pairs"])
    man["subset_of"] = {"suite": str(a.suite), "split": a.split, "pairs": sorted(keep)}
    a.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = a.out.with_name(a.out.name + ".part")
    with tarfile.open(tmp, "w:gz") as tf:
        data = json.dumps(man, indent=1).encode()
        ti = tarfile.TarInfo(f"{a.name}/{MANIFEST}")
        ti.size = len(data)
        tf.addfile(ti, io.BytesIO(data))
        for n in a.only:
            tf.add(names[n].path, arcname=f"{a.name}/{a.split}/{n}")
    tmp.replace(a.out)
    print(f"[suite_archive] {a.out}: {len(a.only)} pairs of {a.split}, {a.out.stat().st_size / 2**20:.1f} MiB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
