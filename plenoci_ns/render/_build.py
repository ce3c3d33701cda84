"""Building the compiled render backends (torch ``cpp_extension`` JIT, cached) and reporting their failures.

A compiled backend that fails to build is never skipped silently: asked for explicitly (``backend="cpu"`` or
``"cuda"``) the build error is raised; under ``backend="auto"`` it is reported once (``warnings.warn`` and the
``plenoci_ns.render`` logger) with the compiler's error and the fix, the render falls back to the torch reference,
and `build_failures()` keeps the message for the reports (``report.json``, checkpoint metadata).
"""

from __future__ import annotations

import logging
import os
import shutil
import subprocess
import sys
import warnings
from typing import Dict

log = logging.getLogger("plenoci_ns.render")

_FAILURES: Dict[str, str] = {}


class BuildError(RuntimeError):
    """A compiled backend cannot be built here; the message says why and how to fix it."""


def require_cxx() -> str:
    """Path of the C++ compiler torch's extension builder will call (``$CXX``, else ``c++``), or a BuildError."""
    cxx = os.environ.get("CXX", "c++")
    path = shutil.which(cxx)
    if path is None:
        raise BuildError(
            f"no C++ compiler found (looked for {cxx!r} on PATH; set CXX to choose another). The compiled CPU renderer "
            "is built on first use and needs one: install g++ (Debian/Ubuntu: `sudo apt-get install g++`, Fedora: "
            "`sudo dnf install gcc-c++`), or render with backend='torch' (the pure-PyTorch reference, slower).")
    return path


def require_ninja() -> str:
    """The ``ninja`` torch's JIT builder will run (from PATH), made the same for every process of one environment;
    returns its version (part of the build folder's name, `plenoci_ns.render.cpu`).

    The pip package (a dependency) puts ninja next to the interpreter, which is not on PATH when the venv's python is
    called directly (as ``make test`` does); another ninja may be on PATH instead (e.g. /usr/bin/ninja). Two ninja
    versions do not read each other's build log (1.13 hashes commands differently from 1.11): each saw the other's
    objects as built by another command line and recompiled everything, so every fresh process alternately run with
    and without the venv activated spent 3-4 minutes rebuilding the CPU renderer. The interpreter's own ninja, where
    it exists, therefore goes first on PATH."""
    here = os.path.dirname(sys.executable)
    own = os.path.join(here, "ninja")
    if os.path.exists(own) and shutil.which("ninja") != own:
        os.environ["PATH"] = here + os.pathsep + os.environ.get("PATH", "")
    path = shutil.which("ninja")
    if path is None:
        raise BuildError("the compiled renderers are built with ninja, which is not installed: `pip install ninja` "
                         "(or `sudo apt-get install ninja-build`), or render with backend='torch'.")
    try:
        out = subprocess.run([path, "--version"], capture_output=True, text=True, timeout=30)
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def compiler_excerpt(exc: BaseException, max_lines: int = 25) -> str:
    """The informative part of a failed build's output: the compiler's error lines (and what follows them)."""
    text = str(exc)
    lines = [ln for ln in text.splitlines() if ln.strip()]
    err = [i for i, ln in enumerate(lines) if "error" in ln.lower()]
    if err:
        start = max(0, err[0] - 2)
        lines = lines[start:start + max_lines]
    else:
        lines = lines[-max_lines:]
    return "\n".join(lines)


def report_failure(backend: str, exc: BaseException, fix: str) -> str:
    """Say once (per backend and process) that ``backend`` could not be built, with the error and the fix; returns
    the message. Later calls return the same message without repeating it."""
    if backend in _FAILURES:
        return _FAILURES[backend]
    detail = str(exc) if isinstance(exc, BuildError) else f"{type(exc).__name__}: {compiler_excerpt(exc)}"
    msg = (f"plenoci_ns.render: the compiled {backend!r} backend could not be built, so backend='auto' renders with "
           f"the torch reference (correct, much slower).\n{detail}\nFix: {fix}")
    _FAILURES[backend] = msg
    log.warning(msg)
    warnings.warn(msg, RuntimeWarning, stacklevel=3)
    return msg


def build_failures() -> Dict[str, str]:
    """Build failures reported so far in this process, backend -> message (empty when every build worked)."""
    return dict(_FAILURES)
