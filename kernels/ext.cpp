// Python bindings of the plenoci CUDA ops (one extension, sources split per op; wrappers in
// plenoci_ns/render/cuda.py).
#include <torch/extension.h>

namespace plenoci {
std::vector<torch::Tensor> render_fwd(
    torch::Tensor tile_offsets, torch::Tensor flatten_ids, int64_t n_tiles_x, int64_t n_tiles_y, int64_t W, int64_t H,
    torch::Tensor cams, torch::Tensor means, torch::Tensor M, torch::Tensor opacity, torch::Tensor colors,
    torch::Tensor dc_do, torch::Tensor zc, torch::Tensor feats, torch::Tensor bg, bool derivatives, int64_t fdim,
    int64_t tangent_mode, bool want_basis);
std::vector<torch::Tensor> sh_colors_fwd(torch::Tensor means, torch::Tensor shs, torch::Tensor origins,
                                         torch::Tensor radii, int64_t degree, bool with_grad);
torch::Tensor eigh5_jacobi(torch::Tensor mats, int64_t sweeps, bool clamp);
torch::Tensor blur_axis(torch::Tensor x, torch::Tensor taps, int64_t axis, bool reflect);
torch::Tensor structure_outer(torch::Tensor g, torch::Tensor ws);
}  // namespace plenoci

PYBIND11_MODULE(TORCH_EXTENSION_NAME, m) {
    m.def("render_fwd", &plenoci::render_fwd, "3DGUT eval3d render of C cameras with plenoptic derivatives");
    m.def("sh_colors_fwd", &plenoci::sh_colors_fwd, "SH colours per (camera, Gaussian) and their origin derivative");
    m.def("blur_axis", &plenoci::blur_axis, "one separable Gaussian blur pass over a channels-last [B, H, W, C]");
    m.def("structure_outer", &plenoci::structure_outer, "weighted Di Zenzo outer products [K, P, 15] -> [P, 5, 5]");
    m.def("eigh5_jacobi", &plenoci::eigh5_jacobi, "eigenvalues of symmetric 5x5 matrices (float32 Jacobi)");
}
