"""Trainer for plenoci-splat: instance clustering and metadata at every checkpoint, resume that works on torch >= 2.6.

Differences from nerfstudio 1.1.5's `Trainer`:
- ``save_checkpoint`` clusters the Gaussians into instance ids first (``_model.instance_ids``) and stores
  ``ckpt["plenoci"]`` (mask source, oracle flag, world-frame record, renderer, MCMC backend); the world-frame record
  is also written to ``plenoci_world_frame.json`` beside ``config.yml``.
- ``_load_checkpoint`` (``--load-dir`` / ``--load-checkpoint``) loads with ``weights_only=False`` (nerfstudio 1.1.5
  pickles numpy objects; torch >= 2.6 refuses them by default, nerfstudio issue 3683), rebuilds the optimisers for
  the loaded number of Gaussians before loading their state (the stock trainer keeps optimisers bound to the
  pre-load parameters) and restores the model's step.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Type

import torch

from nerfstudio.engine.trainer import Trainer, TrainerConfig
from nerfstudio.utils.rich_utils import CONSOLE

from plenoci_ns.render import Camera
from plenoci_ns.render import cpu as cpu_backend
from plenoci_ns.splat.masks import unbanded


@dataclass
class PlenociTrainerConfig(TrainerConfig):
    """nerfstudio's TrainerConfig with the plenoci trainer (clustering + metadata at each checkpoint)."""

    _target: Type = field(default_factory=lambda: PlenociTrainer)

    def save_config(self) -> None:
        """nerfstudio's, with the capture and output paths made absolute first: the run's config.yml then works from
        any folder (ns-plenoci-diff / -view started elsewhere). Same files, so training is unaffected."""
        dm = self.pipeline.datamanager
        for obj in (self, dm, getattr(dm, "dataparser", None)):
            if obj is not None and getattr(obj, "data", None) is not None:
                obj.data = Path(obj.data).resolve()
        self.output_dir = Path(self.output_dir).resolve()
        super().save_config()


class PlenociTrainer(Trainer):
    def _model(self):
        return self.pipeline.module.model if hasattr(self.pipeline, "module") else self.pipeline.model

    def train(self) -> None:
        model = self._model()
        rec = getattr(model, "_plenoci_dataset_meta", {}).get("world_frame")
        if rec is not None:
            self.base_dir.mkdir(parents=True, exist_ok=True)
            (self.base_dir / "plenoci_world_frame.json").write_text(json.dumps(rec, indent=2))
        try:
            super().train()
        finally:  # the compiled CPU backend's kept buffers hold the training's largest frame: free them
            freed = cpu_backend.release_buffers()
            if freed:
                CONSOLE.log(f"plenoci-splat: released {freed / 2**20:.1f} MiB of CPU render buffers")

    def _mask_views(self, model):
        """The training views and their instance masks, as (camera, mask) pairs, for the mask-affinity merge of the
        clustering (only when ``clustering.merge_by_masks`` is on; None otherwise or without masks)."""
        if not getattr(model.config.clustering, "merge_by_masks", False):
            return None
        dm = self.pipeline.module.datamanager if hasattr(self.pipeline, "module") else self.pipeline.datamanager
        cached = getattr(dm, "cached_train", None)
        if not cached or "instance_mask" not in cached[0]:
            return None
        cams = dm.train_dataset.cameras
        if model.config.clustering.vote_masks == "unbanded":
            if getattr(self, "_vote_masks", None) is None:  # computed (or read from the cache) once per training
                self._vote_masks = dm.compute_train_masks(unbanded(dm.config.masks)).masks
            masks = self._vote_masks
        else:
            masks = [cached[i]["instance_mask"] for i in range(len(cached))]
        return [(Camera.from_nerfstudio(cams, i), masks[i]) for i in range(len(cached))]

    def save_checkpoint(self, step: int) -> None:
        model = self._model()
        if hasattr(model, "cluster_instances") and model.instance_features is not None:
            ids = model.cluster_instances(views=self._mask_views(model))
            if ids is not None:
                CONSOLE.log(f"plenoci-splat: {int(ids.max()) + 1 if ids.numel() else 0} instances from "
                            f"{ids.numel()} Gaussians at step {step}")
        if not self.checkpoint_dir.exists():
            self.checkpoint_dir.mkdir(parents=True, exist_ok=True)
        ckpt_path: Path = self.checkpoint_dir / f"step-{step:09d}.ckpt"
        state = {
            "step": step,
            "pipeline": self.pipeline.module.state_dict() if hasattr(self.pipeline, "module")
            else self.pipeline.state_dict(),
            "optimizers": {k: v.state_dict() for (k, v) in self.optimizers.optimizers.items()},
            "schedulers": {k: v.state_dict() for (k, v) in self.optimizers.schedulers.items()},
            "scalers": self.grad_scaler.state_dict(),
        }
        if hasattr(model, "plenoci_metadata"):
            state["plenoci"] = model.plenoci_metadata()
        tmp = ckpt_path.with_suffix(".ckpt.tmp")
        torch.save(state, tmp)
        tmp.replace(ckpt_path)
        if self.config.save_only_latest_checkpoint:
            for f in self.checkpoint_dir.glob("*.ckpt"):
                if f != ckpt_path:
                    f.unlink()

    def _load_checkpoint(self) -> None:
        load_dir, load_checkpoint = self.config.load_dir, self.config.load_checkpoint
        if load_dir is None and load_checkpoint is None:
            CONSOLE.print("No Nerfstudio checkpoint to load, so training from scratch.")
            return
        if load_dir is not None:
            step = self.config.load_step
            if step is None:
                ckpts = sorted(int(p.stem.split("-")[-1]) for p in Path(load_dir).glob("step-*.ckpt"))
                if not ckpts:
                    raise FileNotFoundError(f"{load_dir}: no step-*.ckpt to resume from")
                step = ckpts[-1]
            load_path = Path(load_dir) / f"step-{step:09d}.ckpt"
        else:
            load_path = Path(load_checkpoint)
        if not load_path.exists():
            raise FileNotFoundError(f"{load_path}: checkpoint does not exist")
        loaded = torch.load(load_path, map_location="cpu", weights_only=False)
        self._start_step = loaded["step"] + 1
        self.pipeline.load_pipeline(loaded["pipeline"], loaded["step"])
        model = self._model()
        model.step = loaded["step"]
        # the stock trainer built the optimisers for the parameters before loading (other shapes, other objects)
        self.optimizers = self.setup_optimizers()
        self.optimizers.load_optimizers(loaded["optimizers"])
        if "schedulers" in loaded and self.config.load_scheduler:
            self.optimizers.load_schedulers(loaded["schedulers"])
        self.grad_scaler.load_state_dict(loaded["scalers"])
        CONSOLE.print(f"Done loading Nerfstudio checkpoint from {load_path} (step {loaded['step']})")
