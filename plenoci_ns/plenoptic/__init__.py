"""The PlenoCI feature: plenoptic structure tensor eigenvalues over a local light field (paper sec. 3)."""

from .plenoci import PlenoCIConfig, default_config, plenoci, structure_tensor

__all__ = ["PlenoCIConfig", "default_config", "plenoci", "structure_tensor"]
