"""A nerfstudio dataparser for the scene-pair layout (``../shared/spec/scene-pair-format.md``).

``--data <pair>/before`` or ``--data <pair>/after`` trains one capture of a pair. The split honours the capture's
``train_filenames`` / ``test_filenames`` (else the paper's default: every 5th image held out, see
`plenoci_ns.data.scene_pair.default_split`).

World frame (``world_frame``): the two captures of a pair must end up in one frame, because the diff compares
their Gaussians directly.

- ``pair`` (default): nerfstudio's normalisation (``orientation_method``, ``center_method``, ``auto_scale_poses``,
  ``scale_factor``) is computed from the *before* capture's poses (all frames) and applied to whichever capture is
  trained. Both models then live in the same normalised frame.
- ``data``: no normalisation; the poses are used as stored (the pair's shared frame, scaled by ``scale_factor``).
- ``own``: stock nerfstudio behaviour, normalised per capture. The two models are *not* in one frame; the record
  says ``one_frame: false`` and the diff refuses them.

The record (transform, scale, reference file and its hash) goes into the dataparser outputs' metadata, from there
into the checkpoint (``ckpt["plenoci"]["world_frame"]``) and into ``plenoci_world_frame.json`` beside
``config.yml``.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Literal, Optional, Tuple, Type

import numpy as np
import torch

from nerfstudio.cameras import camera_utils
from nerfstudio.cameras.cameras import CAMERA_MODEL_TO_TYPE, Cameras
from nerfstudio.data.dataparsers.base_dataparser import DataparserOutputs
from nerfstudio.data.dataparsers.nerfstudio_dataparser import Nerfstudio, NerfstudioDataParserConfig
from nerfstudio.data.scene_box import SceneBox
from nerfstudio.utils.rich_utils import CONSOLE

from plenoci_ns.data.scene_pair import ScenePairError, _norm_rel, load_transforms, split_of  # _norm_rel: as split_of


def _sha1(path: Path) -> str:
    return hashlib.sha1(Path(path).read_bytes()).hexdigest()


def read_ply_points(path: Path) -> Tuple[np.ndarray, Optional[np.ndarray]]:
    """Vertices (x, y, z) and colours (red, green, blue as uint8, if present) of a PLY file (ascii or binary).

    A small reader so that seed points load without open3d (which the GPU machine does not have).
    """
    path = Path(path)
    data = path.read_bytes()
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        raise ScenePairError(f"{path}: not a PLY file (no 'ply' magic or 'end_header')")
    header = data[:end].decode("ascii", "replace").splitlines()
    body = data[data.index(b"\n", end) + 1:]
    fmt = next((l.split()[1] for l in header if l.startswith("format")), "ascii")
    props: List[Tuple[str, str]] = []
    n_vert, in_vertex = 0, False
    for line in header:
        t = line.split()
        if not t:
            continue
        if t[0] == "element":
            in_vertex = t[1] == "vertex"
            if in_vertex:
                n_vert = int(t[2])
        elif t[0] == "property" and in_vertex:
            if t[1] == "list":
                raise ScenePairError(f"{path}: list properties on vertices are not supported")
            props.append((t[2], t[1]))
    names = [p[0] for p in props]
    for k in ("x", "y", "z"):
        if k not in names:
            raise ScenePairError(f"{path}: vertex property '{k}' missing")
    if fmt == "ascii":
        rows = body.decode("ascii").split("\n")[:n_vert]
        arr = np.array([[float(v) for v in r.split()[: len(props)]] for r in rows], dtype=np.float64)
        col = {n: arr[:, i] for i, n in enumerate(names)}
    else:
        tmap = {"float": "f4", "float32": "f4", "double": "f8", "float64": "f8", "uchar": "u1", "uint8": "u1",
                "char": "i1", "int8": "i1", "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
                "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4"}
        endian = "<" if "little" in fmt else ">"
        dtype = np.dtype([(n, endian + tmap[t]) for n, t in props])
        rec = np.frombuffer(body, dtype=dtype, count=n_vert)
        col = {n: rec[n] for n in names}
    xyz = np.stack([col["x"], col["y"], col["z"]], -1).astype(np.float32)
    rgb = None
    if all(k in col for k in ("red", "green", "blue")):
        rgb = np.stack([col["red"], col["green"], col["blue"]], -1)
        rgb = (rgb * 255 if rgb.max(initial=0) <= 1.0 and rgb.dtype.kind == "f" else rgb).astype(np.uint8)
    return xyz, rgb


@dataclass
class ScenePairDataParserConfig(NerfstudioDataParserConfig):
    """One capture of a scene pair (<pair>/before or <pair>/after), with one world frame for both captures."""

    _target: Type = field(default_factory=lambda: ScenePairDataParser)
    world_frame: Literal["pair", "data", "own"] = "pair"
    """'pair': normalise with the transform computed from the before capture (one frame for both captures);
    'data': use the stored poses unnormalised; 'own': nerfstudio's per-capture normalisation (not one frame: the
    diff refuses such models)."""
    reference_capture: Optional[Path] = None
    """For world_frame=pair: the capture whose poses define the normalisation. Default: the 'before' folder next
    to --data (--data itself when it is the before capture, or when it has no 'before' sibling)."""
    load_3D_points: bool = True
    """Seed the Gaussians with the capture's point cloud (transforms.json 'ply_file_path') when it has one."""


class ScenePairDataParser(Nerfstudio):
    """Reads a scene-pair capture (nerfstudio transforms.json, pinhole/OpenCV cameras) in the pair's frame."""

    config: ScenePairDataParserConfig

    # ------------------------------------------------------------------ frame
    def _capture_dir(self) -> Path:
        d = Path(self.config.data)
        return d.parent if d.suffix == ".json" else d

    def _reference_dir(self) -> Path:
        if self.config.reference_capture is not None:
            return Path(self.config.reference_capture)
        d = self._capture_dir()
        sib = d.parent / "before"
        return sib if (sib / "transforms.json").is_file() else d

    def _normalisation(self, poses_ref: torch.Tensor) -> Tuple[torch.Tensor, float]:
        c = self.config
        _, T = camera_utils.auto_orient_and_center_poses(poses_ref, method=c.orientation_method,
                                                         center_method=c.center_method)
        moved = T @ poses_ref
        s = 1.0
        if c.auto_scale_poses:
            m = float(torch.max(torch.abs(moved[:, :3, 3])))
            s = 1.0 / m if m > 0 else 1.0
        return T, s * c.scale_factor

    def world_frame_record(self, poses: torch.Tensor) -> Tuple[torch.Tensor, float, Dict[str, Any]]:
        """(transform [3,4], scale, record) applied to this capture's poses."""
        c = self.config
        cap = self._capture_dir()
        base = {"world_frame": c.world_frame, "capture": str(cap.resolve()), "capture_name": cap.name,
                "orientation_method": c.orientation_method, "center_method": c.center_method,
                "auto_scale_poses": c.auto_scale_poses, "scale_factor": c.scale_factor}
        if c.world_frame == "data":
            T = torch.eye(4)[:3]
            s = float(c.scale_factor)
            base.update({"one_frame": True, "reference": None,
                         "note": "stored poses used unnormalised (scaled by scale_factor)"})
        elif c.world_frame == "pair":
            ref = self._reference_dir()
            ref_meta = load_transforms(ref / "transforms.json")
            poses_ref = torch.from_numpy(np.array([f["transform_matrix"] for f in ref_meta["frames"]],
                                                  dtype=np.float32))
            T, s = self._normalisation(poses_ref)
            base.update({"one_frame": True, "reference": str((ref / "transforms.json").resolve()),
                         "reference_sha1": _sha1(ref / "transforms.json"),
                         "note": "normalisation computed from the reference capture's poses, applied to this one"})
        elif c.world_frame == "own":
            T, s = self._normalisation(poses)
            base.update({"one_frame": False, "reference": None,
                         "note": "per-capture nerfstudio normalisation: NOT in the pair's shared frame"})
        else:
            raise ValueError(f"world_frame must be pair|data|own, got {c.world_frame!r}")
        base.update({"transform": T.tolist(), "scale": float(s)})
        return T, float(s), base

    # ------------------------------------------------------------------ outputs
    def _generate_dataparser_outputs(self, split: str = "train") -> DataparserOutputs:
        cap = self._capture_dir()
        meta = load_transforms(cap / "transforms.json")
        train_names, test_names = split_of(meta, cap)
        wanted = set(train_names if split == "train" else test_names)
        if split not in ("train", "val", "test"):
            raise ValueError(f"Unknown dataparser split {split}")
        if not wanted:
            raise ScenePairError(f"{cap / 'transforms.json'}: the {split} split is empty; list frames in "
                                 f"{'train' if split == 'train' else 'test'}_filenames")

        frames = sorted(meta["frames"], key=lambda f: (Path(f["file_path"]).name, f["file_path"]))
        all_poses = torch.from_numpy(np.array([f["transform_matrix"] for f in frames], dtype=np.float32))
        T, s, record = self.world_frame_record(all_poses)
        sel = [i for i, f in enumerate(frames) if _norm_rel(f["file_path"], cap) in wanted]
        if self.config.world_frame != "data":
            CONSOLE.log(f"plenoci scene pair: world frame '{self.config.world_frame}' "
                        f"(scale {s:.4g}, reference {record['reference']})")

        def get(frame, key, cast=float):
            if key in frame:
                return cast(frame[key])
            if key in meta:
                return cast(meta[key])
            raise ScenePairError(f"{cap / 'transforms.json'}: '{key}' missing (top level or per frame)")

        image_filenames, fx, fy, cx, cy, hh, ww, dist, depth_f, mask_f, inst_f = ([] for _ in range(11))
        for i in sel:
            f = frames[i]
            fname = self._get_fname(Path(f["file_path"]), cap)
            if not fname.is_file():
                raise ScenePairError(f"{fname}: image listed in {cap / 'transforms.json'} does not exist")
            image_filenames.append(fname)
            fx.append(get(f, "fl_x")); fy.append(get(f, "fl_y")); cx.append(get(f, "cx")); cy.append(get(f, "cy"))
            hh.append(get(f, "h", int)); ww.append(get(f, "w", int))
            dist.append(camera_utils.get_distortion_params(
                k1=float(f.get("k1", meta.get("k1", 0.0))), k2=float(f.get("k2", meta.get("k2", 0.0))),
                k3=float(f.get("k3", meta.get("k3", 0.0))), k4=float(f.get("k4", meta.get("k4", 0.0))),
                p1=float(f.get("p1", meta.get("p1", 0.0))), p2=float(f.get("p2", meta.get("p2", 0.0)))))
            depth_f.append(cap / f["depth_file_path"] if "depth_file_path" in f else None)
            mask_f.append(cap / f["mask_path"] if "mask_path" in f else None)
            inst_f.append(cap / f["instance_path"] if "instance_path" in f else None)
        if any(m is None for m in mask_f) and not all(m is None for m in mask_f):
            raise ScenePairError(f"{cap / 'transforms.json'}: 'mask_path' is given for some frames only")

        poses = all_poses[sel]
        T4 = torch.cat([T, torch.tensor([[0, 0, 0, 1.0]])], 0)
        poses = T4 @ poses
        poses[:, :3, 3] *= s
        model = meta.get("camera_model", "OPENCV")
        if model not in CAMERA_MODEL_TO_TYPE:
            raise ScenePairError(f"{cap / 'transforms.json'}: camera_model '{model}' unknown; "
                                 f"use one of {sorted(CAMERA_MODEL_TO_TYPE)}")
        cameras = Cameras(
            fx=torch.tensor(fx)[:, None], fy=torch.tensor(fy)[:, None], cx=torch.tensor(cx)[:, None],
            cy=torch.tensor(cy)[:, None], height=torch.tensor(hh)[:, None], width=torch.tensor(ww)[:, None],
            distortion_params=torch.stack(dist, 0), camera_to_worlds=poses[:, :3, :4],
            camera_type=CAMERA_MODEL_TO_TYPE[model],
        )
        assert self.downscale_factor is not None
        cameras.rescale_output_resolution(scaling_factor=1.0 / self.downscale_factor)
        aabb = self.config.scene_scale
        scene_box = SceneBox(aabb=torch.tensor([[-aabb] * 3, [aabb] * 3], dtype=torch.float32))

        metadata: Dict[str, Any] = {
            "depth_filenames": depth_f if all(d is not None for d in depth_f) else None,
            "depth_unit_scale_factor": self.config.depth_unit_scale_factor,
            "mask_color": self.config.mask_color,
            "instance_filenames": inst_f,
            "plenoci": {"world_frame": record},
        }
        if self.config.load_3D_points and "ply_file_path" in meta:
            ply = cap / meta["ply_file_path"]
            if not ply.is_file():
                raise ScenePairError(f"{ply}: ply_file_path of {cap / 'transforms.json'} does not exist")
            xyz, rgb = read_ply_points(ply)
            pts = torch.from_numpy(xyz)
            pts = (torch.cat([pts, torch.ones_like(pts[:, :1])], -1) @ T4.T)[:, :3] * s
            if rgb is None:
                rgb = np.full((xyz.shape[0], 3), 128, dtype=np.uint8)
            metadata.update({"points3D_xyz": pts, "points3D_rgb": torch.from_numpy(rgb)})
        return DataparserOutputs(
            image_filenames=image_filenames, cameras=cameras, scene_box=scene_box,
            mask_filenames=mask_f if mask_f and mask_f[0] is not None else None,
            dataparser_scale=s, dataparser_transform=T, metadata=metadata,
        )


def write_world_frame_record(record: Dict[str, Any], path: Path) -> None:
    """Write the world-frame record (``plenoci_world_frame.json``)."""
    Path(path).write_text(json.dumps(record, indent=2))
