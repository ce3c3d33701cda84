// Python bindings of the CPU rasteriser (plenoci_ns/render/cpu.py builds and loads them).

#include <torch/extension.h>

namespace plenoci_cpu {
std::vector<torch::Tensor> render_fwd(torch::Tensor tile_offsets, torch::Tensor flatten_ids, int64_t tiles_x,
                                      int64_t tiles_y, int64_t W, int64_t H, torch::Tensor M, torch::Tensor gro,
                                      torch::Tensor opacity, torch::Tensor colors, torch::Tensor dc_do,
                                      torch::Tensor zc, torch::Tensor feats, torch::Tensor dirs, torch::Tensor basis,
                                      torch::Tensor bg, torch::Tensor ranges, bool derivatives, bool save_pairs);
std::vector<torch::Tensor> render_bwd(torch::Tensor pair_pos, torch::Tensor pair_ex, torch::Tensor pix_offsets, torch::Tensor tile_offsets,
                                      torch::Tensor flatten_ids, int64_t tiles_x,
                                      int64_t tiles_y, int64_t W, int64_t H, torch::Tensor M, torch::Tensor gro,
                                      torch::Tensor opacity, torch::Tensor colors, torch::Tensor zc,
                                      torch::Tensor feats, torch::Tensor dirs, torch::Tensor bg, torch::Tensor g_rgb,
                                      torch::Tensor g_alpha, torch::Tensor g_depth, torch::Tensor g_depthz,
                                      torch::Tensor g_feat);
std::vector<torch::Tensor> prepare_fwd(torch::Tensor means, torch::Tensor quats, torch::Tensor log_scales,
                                       torch::Tensor logits, torch::Tensor f_dc, torch::Tensor f_rest,
                                       torch::Tensor ids, torch::Tensor origin, torch::Tensor rz, int64_t deg,
                                       double eps, bool with_dc);
std::vector<torch::Tensor> prepare_bwd(torch::Tensor means, torch::Tensor quats, torch::Tensor log_scales,
                                       torch::Tensor logits, torch::Tensor f_dc, torch::Tensor f_rest,
                                       torch::Tensor ids, torch::Tensor origin, torch::Tensor rz, int64_t deg,
                                       double eps, torch::Tensor gM, torch::Tensor ggro, torch::Tensor gop,
                                       torch::Tensor gcol, torch::Tensor gz);
torch::Tensor view_rows(torch::Tensor z, torch::Tensor opacity, double near);
std::vector<torch::Tensor> ellipsoid_ranges(torch::Tensor means, torch::Tensor RS, torch::Tensor opacity,
                                            torch::Tensor origin, torch::Tensor rot, double fx, double fy, double cx,
                                            double cy, int64_t W, int64_t H);
std::vector<torch::Tensor> expand_tiles(torch::Tensor ranges, torch::Tensor onscreen, int64_t tile, int64_t tiles_x,
                                        int64_t tiles_y);
int64_t fwd_buffer_bytes();
int64_t release_fwd_buffers();
int64_t bwd_buffer_bytes();
int64_t release_bwd_buffers();
}  // namespace plenoci_cpu

PYBIND11_MODULE(TORCH_EXTENSION_NAME, m) {
    m.def("render_fwd", &plenoci_cpu::render_fwd,
          "3DGUT eval3d render with plenoptic derivatives on CPU (OpenMP over tiles); optionally the contributing "
          "rows of every pixel for the backward pass");
    m.def("render_bwd", &plenoci_cpu::render_bwd,
          "backward of the blend w.r.t. M, gro, opacity, colours, z, features and background");
    m.def("prepare_fwd", &plenoci_cpu::prepare_fwd,
          "per-view pre-pass of the kept rows: M, RS, gro, opacity, colours, dc/do, z, means (intersect.prepare_view)");
    m.def("prepare_bwd", &plenoci_cpu::prepare_bwd,
          "backward of the pre-pass to means, quats, log scales, opacity logits and SH coefficients");
    m.def("view_rows", &plenoci_cpu::view_rows,
          "ids of a view's rows (depth >= near, opacity >= 1/255), stably sorted by depth (intersect.view_rows)");
    m.def("ellipsoid_ranges", &plenoci_cpu::ellipsoid_ranges,
          "per-row pixel ranges of the 1/255 ellipsoids and their onscreen mask (intersect.ellipsoid_pixel_ranges)");
    m.def("expand_tiles", &plenoci_cpu::expand_tiles,
          "per-tile lists of rows, depth order kept, from per-row pixel or tile ranges (intersect._expand_tiles)");
    m.def("kept_buffer_bytes",
          [] { return plenoci_cpu::fwd_buffer_bytes() + plenoci_cpu::bwd_buffer_bytes(); },
          "bytes held by the buffers kept between calls (forward pair staging, backward gradients; capacity)");
    m.def("release_buffers",
          [] { return plenoci_cpu::release_fwd_buffers() + plenoci_cpu::release_bwd_buffers(); },
          "free the buffers kept between calls; returns the bytes freed (the next call allocates them again)");
}
