"""Pack trained plenoci-splat runs small enough to come back from the device machine, and unpack them here.

The device tool returns at most 8 files of 16 MiB from a call; a 20k-Gaussian checkpoint with its optimiser state is
~7 MiB. ``pack`` keeps what a diff, a re-clustering and the instance benchmark read: the model's state
(``pipeline``: Gaussian parameters, instance features and ids; means in float32, the rest in float16), the step,
the ``plenoci`` metadata and the run folder's small files (config.yml, plenoci_world_frame.json,
dataparser_transforms.json); the optimiser, scheduler and scaler states are dropped (such a run cannot be resumed).
``unpack`` writes the runs back as ``<dest>/<name>/plenoci-splat/<stamp>/`` with the parameters in float32 and
``--replace OLD=NEW`` applied to the text files (the capture paths of the other machine).

    python tools/pack_runs.py pack --runs-dir /tmp/suite_runs/runs --out $OUT --per-file 8        # there
    python tools/pack_runs.py unpack /work/.device/N/runs_*.pt --dest /tmp/gpu_runs --replace /tmp/suite=/data   # here
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

SMALL_FILES = ("config.yml", "plenoci_world_frame.json", "dataparser_transforms.json")


def _runs(runs_dir: Path):
    """(name, run folder, checkpoint) of every run with a checkpoint (the newest checkpoint of the newest run)."""
    out = []
    for name_dir in sorted(p for p in runs_dir.iterdir() if p.is_dir()):
        done = sorted(c.parent for c in name_dir.glob("plenoci-splat/*/config.yml")
                      if any((c.parent / "nerfstudio_models").glob("step-*.ckpt")))
        if done:
            out.append((name_dir.name, done[-1], sorted((done[-1] / "nerfstudio_models").glob("step-*.ckpt"))[-1]))
    return out


def pack(runs_dir: Path, out: Path, per_file: int) -> int:
    import torch

    runs = _runs(runs_dir)
    if not runs:
        raise SystemExit(f"{runs_dir}: no run with a checkpoint (<name>/plenoci-splat/<stamp>/nerfstudio_models)")
    out.mkdir(parents=True, exist_ok=True)
    for i in range(0, len(runs), per_file):
        bundle = {}
        for name, run, ck in runs[i:i + per_file]:
            st = torch.load(ck, map_location="cpu", weights_only=False)
            pipe = {k: (v if not torch.is_floating_point(v) or k.endswith(".means") else v.half())
                    for k, v in st["pipeline"].items()}
            bundle[name] = {"stamp": run.name, "ckpt": ck.name, "step": st["step"], "pipeline": pipe,
                            "plenoci": st.get("plenoci", {}),
                            "files": {f: (run / f).read_text() for f in SMALL_FILES if (run / f).exists()}}
        path = out / f"runs_{i // per_file}.pt"
        torch.save(bundle, path)
        print(f"[pack_runs] {path}: {len(bundle)} runs, {path.stat().st_size / 2**20:.1f} MiB", flush=True)
    return 0


def _replace_paths(text: str, subs) -> str:
    """``text`` with every OLD=NEW of ``subs`` applied: as plain text (JSON files), and to the paths a nerfstudio
    config.yml stores as ``!!python/object/apply:pathlib.PosixPath`` followed by one ``- part`` line per path part
    (``/tmp/suite`` is written there as ``- /``, ``- tmp``, ``- suite``, so a plain text replacement misses it)."""
    for old, new in subs:
        text = text.replace(old, new)
    def indent(line: str) -> str:
        return line[:len(line) - len(line.lstrip())]

    lines, out, i = text.split("\n"), [], 0
    while i < len(lines):
        out.append(lines[i])
        i += 1
        if not out[-1].rstrip().endswith("pathlib.PosixPath") or i == len(lines) or \
                not lines[i].lstrip().startswith("- "):
            continue
        pad, j = indent(lines[i]), i
        while j < len(lines) and lines[j].lstrip().startswith("- ") and indent(lines[j]) == pad:
            j += 1
        path = str(Path(*(ln.strip()[2:] for ln in lines[i:j])))
        for old, new in subs:
            if path == old or path.startswith(old.rstrip("/") + "/"):
                path = new + path[len(old):]
        out.extend(f"{pad}- {part}" for part in Path(path).parts)  # parts[0] is "/" for an absolute path
        i = j
    return "\n".join(out)


def unpack(files, dest: Path, replace, overwrite: bool) -> int:
    import torch

    subs = [r.split("=", 1) for r in replace]
    for f in files:
        bundle = torch.load(f, map_location="cpu", weights_only=False)
        for name, r in bundle.items():
            run = dest / name / "plenoci-splat" / r["stamp"]
            if run.exists() and not overwrite:
                raise SystemExit(f"{run} exists: pass --overwrite to replace it")
            (run / "nerfstudio_models").mkdir(parents=True, exist_ok=True)
            for fn, text in r["files"].items():
                (run / fn).write_text(_replace_paths(text, subs))
            pipe = {k: (v.float() if torch.is_floating_point(v) else v) for k, v in r["pipeline"].items()}
            torch.save({"step": r["step"], "pipeline": pipe, "optimizers": {}, "schedulers": {}, "scalers": {},
                        "plenoci": r["plenoci"]}, run / "nerfstudio_models" / r["ckpt"])
            print(f"[pack_runs] {run}", flush=True)
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("pack", help="runs -> runs_<i>.pt bundles")
    p.add_argument("--runs-dir", type=Path, required=True, help="folder of <name>/plenoci-splat/<stamp>/ runs")
    p.add_argument("--out", type=Path, required=True, help="folder for the bundles")
    p.add_argument("--per-file", type=int, default=8, help="runs per bundle (a 12k-Gaussian run packs to about 0.9 MiB, a 20k one to 1.5 MiB)")
    u = sub.add_parser("unpack", help="bundles -> runs")
    u.add_argument("files", type=Path, nargs="+", help="runs_<i>.pt bundles")
    u.add_argument("--dest", type=Path, required=True, help="folder the runs are written to (<dest>/<name>/...)")
    u.add_argument("--replace", action="append", default=[], metavar="OLD=NEW", help="text substitution in the run files")
    u.add_argument("--overwrite", action="store_true", help="replace runs already in --dest")
    a = ap.parse_args(argv)
    if a.cmd == "pack":
        return pack(a.runs_dir, a.out, a.per_file)
    return unpack(a.files, a.dest, a.replace, a.overwrite)


if __name__ == "__main__":
    sys.exit(main())
