// Real spherical-harmonics basis constants, degrees 0-3, in gsplat 1.5.3's ordering and signs
// (SphericalHarmonicsCUDA.cu): the one C++/CUDA copy, used by kernels/sh_colors_fwd.cu (as float) and
// kernels/cpu/prepare.cpp (as double). The Python copy is plenoci_ns/render/sh.py; tests/test_sh_constants.py
// checks that the two agree to the last digit.
#pragma once

namespace plenoci_sh {
constexpr double C0 = 0.28209479177387814;  // 1 / (2 sqrt(pi)): colour = features_dc * C0 + 0.5
constexpr double C1 = 0.48860251190292;
constexpr double A2 = 0.5462742152960395;
constexpr double B2 = -1.092548430592079;
constexpr double C2a = 0.9461746957575601;
constexpr double C2b = 0.3153915652525201;
constexpr double D3 = -0.5900435899266435;
constexpr double E3 = 1.445305721320277;
constexpr double F3a = 2.285228997322329;
constexpr double F3b = 0.4570457994644658;
constexpr double G3a = 1.865881662950577;
constexpr double G3b = 1.119528997770346;
}  // namespace plenoci_sh
