"""Pinhole camera in nerfstudio's convention, and the rays and tangent bases the renderers use."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
import torch
from torch import Tensor

# OpenGL (nerfstudio: x right, y up, z back) -> OpenCV (gsplat: x right, y down, z forward) camera axes.
_GL_TO_CV = (1.0, -1.0, -1.0)


@dataclass
class Camera:
    """One pinhole camera.

    Attributes:
        c2w: [4, 4] (or [3, 4]) camera-to-world, nerfstudio's OpenGL convention (x right, y up, z back).
        fx, fy, cx, cy: intrinsics in pixels (principal point in pixel units, pixel centres at +0.5).
        width, height: image size in pixels.
    """

    c2w: Tensor
    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    def __post_init__(self) -> None:
        if self.c2w.shape == (3, 4):
            bottom = torch.tensor([[0, 0, 0, 1]], dtype=self.c2w.dtype, device=self.c2w.device)
            self.c2w = torch.cat([self.c2w, bottom], 0)
        if self.c2w.shape != (4, 4):
            raise ValueError(f"c2w must be [4,4] or [3,4], got {tuple(self.c2w.shape)}")
        self.fx, self.fy, self.cx, self.cy = float(self.fx), float(self.fy), float(self.cx), float(self.cy)
        self.width, self.height = int(self.width), int(self.height)
        if self.width <= 0 or self.height <= 0 or self.fx <= 0 or self.fy <= 0:
            raise ValueError(f"bad camera size/focal: {self.width}x{self.height}, f=({self.fx},{self.fy})")

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_nerfstudio(cls, cameras, index: int = 0) -> "Camera":
        """From a nerfstudio ``Cameras`` object (pinhole; undistorted images, as FullImageDatamanager gives)."""
        c = cameras[index] if cameras.shape else cameras
        c2w = c.camera_to_worlds.reshape(3, 4)
        return cls(c2w=c2w, fx=float(c.fx), fy=float(c.fy), cx=float(c.cx), cy=float(c.cy),
                   width=int(c.width), height=int(c.height))

    @classmethod
    def look_at(cls, eye, target, up=(0.0, 0.0, 1.0), *, width: int, height: int, fov_deg: float = 60.0,
                dtype=torch.float32, device=None) -> "Camera":
        """A camera at ``eye`` looking at ``target`` (world ``up``), horizontal field of view ``fov_deg``."""
        eye = torch.as_tensor(eye, dtype=dtype, device=device)
        target = torch.as_tensor(target, dtype=dtype, device=device)
        up = torch.as_tensor(up, dtype=dtype, device=device)
        back = eye - target
        back = back / back.norm()
        right = torch.linalg.cross(up, back)
        right = right / right.norm()
        cam_up = torch.linalg.cross(back, right)
        c2w = torch.eye(4, dtype=dtype, device=device)
        c2w[:3, 0], c2w[:3, 1], c2w[:3, 2], c2w[:3, 3] = right, cam_up, back, eye
        f = 0.5 * width / math.tan(math.radians(fov_deg) / 2)
        return cls(c2w=c2w, fx=f, fy=f, cx=width / 2, cy=height / 2, width=width, height=height)

    # ------------------------------------------------------------------ geometry
    @property
    def dtype(self) -> torch.dtype:
        return self.c2w.dtype

    @property
    def device(self) -> torch.device:
        return self.c2w.device

    def to(self, device=None, dtype=None) -> "Camera":
        return replace(self, c2w=self.c2w.to(device=device, dtype=dtype))

    @property
    def origin(self) -> Tensor:
        """[3] camera centre in world space."""
        return self.c2w[:3, 3]

    def rotation_cv(self) -> Tensor:
        """[3,3] camera-to-world rotation with OpenCV axes (x right, y down, z forward)."""
        return self.c2w[:3, :3] * self.c2w.new_tensor(_GL_TO_CV)

    def viewmat(self) -> Tensor:
        """[4,4] world-to-camera, OpenCV axes: what gsplat's ``rasterization(viewmats=...)`` takes."""
        R = self.rotation_cv()
        w2c = torch.eye(4, dtype=self.dtype, device=self.device)
        w2c[:3, :3] = R.T
        w2c[:3, 3] = -R.T @ self.origin
        return w2c

    def K(self) -> Tensor:
        """[3,3] intrinsics matrix."""
        return torch.tensor([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1]],
                            dtype=self.dtype, device=self.device)

    def translated(self, offset: Tensor) -> "Camera":
        """Same orientation, centre moved by a world-space ``offset`` [3]."""
        c2w = self.c2w.clone()
        c2w[:3, 3] = c2w[:3, 3] + offset.to(c2w)
        return replace(self, c2w=c2w)

    def rotated(self, R: Tensor) -> "Camera":
        """Camera rotated about its own centre by the world-space rotation ``R`` [3,3]."""
        c2w = self.c2w.clone()
        c2w[:3, :3] = R.to(c2w) @ c2w[:3, :3]
        return replace(self, c2w=c2w)

    def ray_directions(self) -> Tensor:
        """[H, W, 3] unit world-space ray directions through pixel centres (gsplat's PerfectPinhole model)."""
        dt, dev = self.dtype, self.device
        j = torch.arange(self.width, dtype=dt, device=dev) + 0.5
        i = torch.arange(self.height, dtype=dt, device=dev) + 0.5
        x = (j - self.cx) / self.fx
        y = (i - self.cy) / self.fy
        d_cam = torch.stack(torch.broadcast_tensors(x[None, :], y[:, None], torch.ones_like(y[:, None] * x[None, :])), -1)
        d_cam = d_cam / d_cam.norm(dim=-1, keepdim=True)
        return d_cam @ self.rotation_cv().T


def tangent_basis(dirs: Tensor, camera: Camera, kind: str = "camera") -> Tensor:
    """[..., 2, 3] the two direction-derivative axes (u, v) for unit rays ``dirs`` [..., 3].

    ``kind="camera"`` (default): the camera's x (right) and y (up, OpenGL) axes projected onto the plane
    orthogonal to each ray and orthonormalised (Gram-Schmidt, x first). Rotating the world together with the
    camera rotates u and v with it, so derivatives along them do not depend on the world's orientation.

    ``kind="angular"``: the paper's azimuth/elevation parametrisation (supplementary, J_ang) about the world
    reference axis z: ``d = (cos th cos ph, cos th sin ph, sin th)``; u = dd/dphi, v = dd/dtheta (columns of
    J_ang). dd/dphi has length cos(theta), so these are not unit vectors; they are singular at the poles.
    """
    if kind == "camera":
        ex = camera.c2w[:3, 0].to(dirs)
        ey = camera.c2w[:3, 1].to(dirs)
        u = ex - (dirs @ ex)[..., None] * dirs
        u = u / u.norm(dim=-1, keepdim=True)
        v = ey - (dirs @ ey)[..., None] * dirs
        v = v - (v * u).sum(-1, keepdim=True) * u
        v = v / v.norm(dim=-1, keepdim=True)
        return torch.stack([u, v], dim=-2)
    if kind == "angular":
        x, y, z = dirs.unbind(-1)
        phi = torch.atan2(y, x)
        th = torch.asin(z.clamp(-1.0, 1.0))
        d_phi = torch.stack([-torch.sin(phi) * torch.cos(th), torch.cos(phi) * torch.cos(th), torch.zeros_like(th)], -1)
        d_th = torch.stack([-torch.cos(phi) * torch.sin(th), -torch.sin(phi) * torch.sin(th), torch.cos(th)], -1)
        return torch.stack([d_phi, d_th], dim=-2)
    raise ValueError(f"tangent basis must be 'camera' or 'angular', got {kind!r}")


def rotation_about(axis: Tensor, angle: float) -> Tensor:
    """[3,3] Rodrigues rotation about a unit ``axis`` by ``angle`` radians."""
    a = axis / axis.norm()
    K = torch.zeros(3, 3, dtype=a.dtype, device=a.device)
    K[0, 1], K[0, 2], K[1, 2] = -a[2], a[1], -a[0]
    K = K - K.T
    I = torch.eye(3, dtype=a.dtype, device=a.device)
    return I + math.sin(angle) * K + (1 - math.cos(angle)) * (K @ K)

