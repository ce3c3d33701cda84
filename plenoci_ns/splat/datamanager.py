"""FullImageDatamanager plus per-image instance masks (``batch["instance_mask"]``, [H,W] int64, -1 unlabelled)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, Type, Union

import numpy as np
import torch

from nerfstudio.data.datamanagers.full_images_datamanager import FullImageDatamanager, FullImageDatamanagerConfig
from nerfstudio.utils.rich_utils import CONSOLE

from plenoci_ns.splat.dataparser import ScenePairDataParserConfig
from plenoci_ns.splat.masks import InstanceMaskConfig, MaskSourceError, compute_masks


@dataclass
class PlenociDataManagerConfig(FullImageDatamanagerConfig):
    """Full images and cameras (splatfacto's datamanager) plus instance masks for the instance-feature loss."""

    _target: Type = field(default_factory=lambda: PlenociDataManager)
    dataparser: ScenePairDataParserConfig = field(default_factory=ScenePairDataParserConfig)
    """The scene-pair capture reader (honours train/test_filenames; one world frame for both captures)."""
    masks: InstanceMaskConfig = field(default_factory=InstanceMaskConfig)
    """Per-image instance masks (sam / folder / classical / auto)."""
    use_masks: bool = True
    """Compute / load instance masks for the training images (needed when instance features are trained)."""
    cache_images_type: Literal["uint8", "float32"] = "uint8"
    """Image type held in memory (uint8 saves memory, as splatfacto)."""


class PlenociDataManager(FullImageDatamanager):
    config: PlenociDataManagerConfig

    def __init__(self, config: PlenociDataManagerConfig, device: Union[torch.device, str] = "cpu",
                 test_mode: Literal["test", "val", "inference"] = "val", world_size: int = 1, local_rank: int = 0,
                 **kwargs):
        if str(device).startswith("cpu") and config.cache_images == "cpu":
            config.cache_images = "gpu"  # 'gpu' means 'on the training device'; 'cpu' pins memory, needs CUDA
        super().__init__(config, device=device, test_mode=test_mode, world_size=world_size,
                         local_rank=local_rank, **kwargs)
        meta = self.train_dataset.metadata.setdefault("plenoci", {})
        if test_mode == "inference" or not self.config.use_masks:
            meta["masks"] = {"source": "none", "oracle": False,
                             "reason": "inference" if test_mode == "inference" else "use_masks=False"}
            return
        self._attach_masks(meta)

    def _attach_masks(self, meta) -> None:
        ds = self.train_dataset
        cams = ds.cameras
        if self.config.masks.source == "folder" and cams.distortion_params is not None and \
                bool(torch.any(cams.distortion_params != 0)):
            raise MaskSourceError(
                f"{self.config.dataparser.data}: the cameras are distorted; nerfstudio undistorts the images but "
                "precomputed mask PNGs would not match. Undistort the masks first or use source=classical/sam")
        cached = self.cached_train  # loads (and undistorts) the training images
        ms = self.compute_train_masks(self.config.masks)
        for i, m in enumerate(ms.masks):
            cached[i]["instance_mask"] = torch.from_numpy(m).to(cached[i]["image"].device)
        meta["masks"] = ms.metadata()
        if ms.oracle:
            meta["oracle"] = True

    def compute_train_masks(self, cfg: InstanceMaskConfig):
        """Masks of the training images under the mask settings ``cfg`` (computed once per setting and cached, see
        `compute_masks`); the training itself uses ``self.config.masks``."""
        ds = self.train_dataset
        cached = self.cached_train

        def image(i: int) -> np.ndarray:
            im = cached[i]["image"]
            return im[..., :3].cpu().numpy()

        inst = ds.metadata.get("instance_filenames")
        depth = ds.metadata.get("depth_filenames")
        cams = ds.cameras  # after cached_train: intrinsics of the undistorted images
        distorted = cams.distortion_params is not None and bool(torch.any(cams.distortion_params != 0))
        # depth maps are not undistorted with the images: no geometric segmentation of distorted captures
        intr = None if distorted else [(float(cams.fx[i]), float(cams.fy[i]), float(cams.cx[i]), float(cams.cy[i]))
                                       for i in range(len(cams))]
        return compute_masks(cfg, Path(self.config.dataparser.data), ds.image_filenames, image,
                             instance_paths=inst, depth_paths=depth, intrinsics=intr, log=CONSOLE.log)
