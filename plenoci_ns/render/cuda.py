"""CUDA backend: placeholder until the kernel lands (this module is replaced in the same session)."""


def available() -> bool:
    return False


def render_cuda(*args, **kwargs):
    raise RuntimeError("CUDA backend not built yet")
