"""Run-time checks of the environment that pyproject.toml cannot express."""

from __future__ import annotations

MIN_GSPLAT = (1, 5, 2)  # first release with 3DGUT (rasterization(with_ut=True, with_eval3d=True))


class EnvironmentError_(RuntimeError):
    pass


def _parse(v: str):
    out = []
    for part in v.split("+")[0].split("."):
        num = "".join(ch for ch in part if ch.isdigit())
        out.append(int(num) if num else 0)
    return tuple(out + [0] * (3 - len(out)))


def require_gsplat():
    """Import gsplat and refuse releases older than 1.5.2 (nerfstudio 1.1.5 pins 1.4.0, which has no 3DGUT)."""
    try:
        import gsplat  # local: imported when called, so a missing or old gsplat gets the fix (CPU paths never need it)
    except ImportError as e:
        raise EnvironmentError_("gsplat is not installed. Install it over nerfstudio with "
                                "`pip install --no-deps gsplat==1.5.3` (make install does this).") from e
    version = getattr(gsplat, "__version__", "0")
    if _parse(version) < MIN_GSPLAT:
        raise EnvironmentError_(
            f"gsplat {version} is installed but plenoci-ns needs >= 1.5.2 for 3DGUT (with_ut / with_eval3d). "
            "nerfstudio 1.1.5 pins gsplat==1.4.0; reinstall the newer one over it: "
            "`pip install --no-deps gsplat==1.5.3`.")
    return gsplat
