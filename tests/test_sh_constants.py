"""The SH basis constants have one C++/CUDA copy (kernels/sh_constants.h) and one Python copy
(plenoci_ns/render/sh.py); the kernels include the header rather than writing the numbers again."""

import re

from plenoci_ns.render import sh
from plenoci_ns.resources import data_dir


def test_header_and_python_constants_agree_and_kernels_use_the_header():
    kernels = data_dir("kernels")
    text = (kernels / "sh_constants.h").read_text()
    header = {k: float(v) for k, v in re.findall(r"constexpr double (\w+) = ([-0-9.e]+);", text)}
    py = {"C0": sh.C0, "C1": sh._C1, "A2": sh._A2, "B2": sh._B2, "C2a": sh._C2a, "C2b": sh._C2b, "D3": sh._D3,
          "E3": sh._E3, "F3a": sh._F3a, "F3b": sh._F3b, "G3a": sh._G3a, "G3b": sh._G3b}
    assert header == py
    for src in (kernels / "sh_colors_fwd.cu", kernels / "cpu" / "prepare.cpp"):
        body = src.read_text()
        assert "sh_constants.h" in body, src
        assert "0.4886025" not in body and "0.2820947" not in body, f"{src} writes an SH constant again"
