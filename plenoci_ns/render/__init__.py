"""Rendering and plenoptic derivatives of a 3DGUT (ray-evaluated) Gaussian scene.

Public API (later stages and external checks call these names):

- `Gaussians`: the scene (splatfacto's parameters), `Gaussians.from_nerfstudio_checkpoint(path)`.
- `Camera`: a pinhole camera in nerfstudio's OpenGL convention, `Camera.from_nerfstudio(cameras, i)`.
- `render(gaussians, camera, derivatives=..., features=..., backend=...)`: colour, alpha, depth, dominant
  primitive and, with ``derivatives=True``, the 15 plenoptic derivative channels, in one pass.
"""

from .api import render
from .camera import Camera, rotation_about, tangent_basis
from .gaussians import CheckpointError, Gaussians

__all__ = ["render", "Camera", "Gaussians", "CheckpointError", "tangent_basis", "rotation_about"]
