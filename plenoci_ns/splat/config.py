"""The ``plenoci-splat`` method (entry point ``nerfstudio.method_configs``: ``plenoci_ns.splat.config:plenoci_splat``).

    ns-train plenoci-splat --data <pair>/before          # trains on CUDA (gsplat 3DGUT) or CPU (reference)
    ns-train plenoci-splat --help                        # every option, with explanations

Optimiser settings are splatfacto's (nerfstudio 1.1.5), plus ``instance_features``: every per-Gaussian parameter
needs its own optimiser key so that MCMC relocation / sample-add carry its Adam state along.
"""

from __future__ import annotations

from nerfstudio.configs.base_config import ViewerConfig
from nerfstudio.engine.optimizers import AdamOptimizerConfig
from nerfstudio.engine.schedulers import ExponentialDecaySchedulerConfig
from nerfstudio.pipelines.base_pipeline import VanillaPipelineConfig
from nerfstudio.plugins.types import MethodSpecification

from plenoci_ns.splat.datamanager import PlenociDataManagerConfig
from plenoci_ns.splat.model import PlenociSplatModelConfig
from plenoci_ns.splat.trainer import PlenociTrainerConfig


def plenoci_optimizers(max_steps: int = 30000) -> dict:
    """splatfacto's optimisers (nerfstudio 1.1.5 method_configs) plus the instance features."""
    return {
        "means": {"optimizer": AdamOptimizerConfig(lr=1.6e-4, eps=1e-15),
                  "scheduler": ExponentialDecaySchedulerConfig(lr_final=1.6e-6, max_steps=max_steps)},
        "features_dc": {"optimizer": AdamOptimizerConfig(lr=0.0025, eps=1e-15), "scheduler": None},
        "features_rest": {"optimizer": AdamOptimizerConfig(lr=0.0025 / 20, eps=1e-15), "scheduler": None},
        "opacities": {"optimizer": AdamOptimizerConfig(lr=0.05, eps=1e-15), "scheduler": None},
        "scales": {"optimizer": AdamOptimizerConfig(lr=0.005, eps=1e-15), "scheduler": None},
        "quats": {"optimizer": AdamOptimizerConfig(lr=0.001, eps=1e-15), "scheduler": None},
        "instance_features": {"optimizer": AdamOptimizerConfig(lr=0.01, eps=1e-15), "scheduler": None},
        "camera_opt": {"optimizer": AdamOptimizerConfig(lr=1e-4, eps=1e-15),
                       "scheduler": ExponentialDecaySchedulerConfig(lr_final=5e-7, max_steps=max_steps,
                                                                    warmup_steps=1000, lr_pre_warmup=0)},
        "bilateral_grid": {"optimizer": AdamOptimizerConfig(lr=2e-3, eps=1e-15),
                           "scheduler": ExponentialDecaySchedulerConfig(lr_final=1e-4, max_steps=max_steps,
                                                                        warmup_steps=1000, lr_pre_warmup=0)},
    }


def plenoci_trainer_config(max_steps: int = 30000) -> PlenociTrainerConfig:
    return PlenociTrainerConfig(
        method_name="plenoci-splat",
        steps_per_eval_image=100,
        steps_per_eval_batch=0,
        steps_per_save=2000,
        steps_per_eval_all_images=1000,
        max_num_iterations=max_steps,
        mixed_precision=False,
        pipeline=VanillaPipelineConfig(
            datamanager=PlenociDataManagerConfig(),
            model=PlenociSplatModelConfig(),
        ),
        optimizers=plenoci_optimizers(max_steps),
        viewer=ViewerConfig(num_rays_per_chunk=1 << 15),
        vis="viewer",
    )


def tiny_trainer_config(capture, output_dir, steps: int = 400, device: str = "cpu",
                        renderer: str = "reference") -> PlenociTrainerConfig:
    """Preset for tiny generated captures (tests, ``make demo``): CPU by default, no viewer or periodic evals,
    classical masks (no weights, no ground truth: not an oracle), MCMC capped at 3000 Gaussians."""
    cfg = plenoci_trainer_config(max_steps=steps)
    cfg.machine.device_type = device
    cfg.vis = "tensorboard"
    cfg.output_dir = output_dir
    cfg.data = capture
    cfg.pipeline.datamanager.data = capture
    cfg.steps_per_eval_image = 0
    cfg.steps_per_eval_all_images = 0
    cfg.steps_per_save = 10**9
    m = cfg.pipeline.model
    m.renderer = renderer
    m.num_downscales = 0
    m.background_color = "black"
    m.sh_degree = 1
    m.refine_every = 25
    m.refine_start_iter = 50
    m.refine_stop_iter = int(steps * 0.8)
    m.cap_max = 3000
    m.instance_warmup = steps // 3
    cfg.pipeline.datamanager.masks.source = "classical"
    return cfg


def train(cfg: PlenociTrainerConfig):
    """Run a trainer config to the end (as ns-train does); returns the run's config.yml."""
    cfg.set_timestamp()
    cfg.save_config()
    trainer = cfg.setup(local_rank=0, world_size=1)
    trainer.setup()
    trainer.train()
    return cfg.get_base_dir() / "config.yml"


plenoci_splat = MethodSpecification(
    config=plenoci_trainer_config(),
    description="PlenoCI instance-aware 3DGUT splatfacto: gsplat eval3d (CUDA) or reference renderer (CPU), "
                "MCMC densification, scale epsilon, contrastive instance features clustered into instance ids.",
)
