// CPU tile lists (plenoci_ns/render/cpu.py `tile_lists_cpu`): the exact culling's per-row pixel ranges and the
// per-tile lists of rows, as plenoci_ns/render/intersect.py builds them with PyTorch ops (`ellipsoid_pixel_bounds`,
// `ellipsoid_pixel_ranges`, `_expand_tiles`), which stay the reference (tests/test_render_cpu.py compares both).
//
// Pixel ranges, per row (float64 whatever the input dtype): camera coordinates m = Rcv^T (mu - o), camera-frame
// covariance Sig = (Rcv^T R S)(Rcv^T R S)^T, k2 = 2 ln(max(opacity, 1/255) 255) (1 + 1e-3) + 1e-6; the ellipsoid's
// tangent planes through the camera centre give per image axis the quadratic a t^2 - 2 b t + cc = 0 with
// a = Z^2 - k2 Sig_zz, b = P Z - k2 Sig_pz, cc = P^2 - k2 Sig_pp, bounds f (b -+ sqrt(b^2 - a cc)) / a + c -+ 1 px;
// a row whose ellipsoid reaches the camera plane (a <= 1e-12) or with a negative discriminant covers the whole
// image. Pixels j whose centre j + 0.5 lies in [x0, x1]: j0 = ceil(x0 - 0.5), j1 = floor(x1 - 0.5), clipped.
// Lists: every row (in depth order) is listed for the tiles its range covers; a counting sort on tile id keeps the
// depth order within each tile (the reference's stable sort).

#include "common.h"

namespace plenoci_cpu {

namespace {

// tile_offsets [n_tiles + 1], flatten_ids [n_isects] from per-row inclusive ranges rg[r] = (x0, x1, y0, y1) of pixels
// (tile = TILE) or of tiles (tile = 1), only rows with on[r], in row order within each tile; a range end < 0 counts
// as tile 0 (intersect.py: j1.clamp_min(0) // tile)
std::vector<torch::Tensor> expand(const int32_t *rg, const bool *on, int64_t n, int64_t tx_n, int64_t ty_n,
                                  int32_t tile) {
    const int64_t n_tiles = tx_n * ty_n;
    auto offsets = torch::zeros({n_tiles + 1}, torch::kLong);
    int64_t *off = offsets.data_ptr<int64_t>();
    auto tile_of = [tile](int32_t px) { return px < 0 ? 0 : px / tile; };
    // each row's tile range, computed once (an integer division by the run-time tile size each)
    std::vector<int32_t> tr(n * 4);
    for (int64_t r = 0; r < n; ++r) {
        if (!on[r]) continue;
        const int32_t *q = rg + r * 4;
        int32_t *t = &tr[r * 4];
        for (int k = 0; k < 4; ++k) t[k] = tile_of(q[k]);
        for (int32_t ty = t[2]; ty <= t[3]; ++ty)
            for (int32_t tx = t[0]; tx <= t[1]; ++tx) ++off[ty * tx_n + tx + 1];
    }
    for (int64_t t = 0; t < n_tiles; ++t) off[t + 1] += off[t];
    auto ids = torch::empty({off[n_tiles]}, torch::kLong);
    int64_t *pid = ids.data_ptr<int64_t>();
    std::vector<int64_t> fill(off, off + n_tiles);
    for (int64_t r = 0; r < n; ++r) {
        if (!on[r]) continue;
        const int32_t *t = &tr[r * 4];
        for (int32_t ty = t[2]; ty <= t[3]; ++ty)
            for (int32_t tx = t[0]; tx <= t[1]; ++tx) pid[fill[ty * tx_n + tx]++] = r;
    }
    return {offsets, ids};
}

template <typename S>
void pixel_ranges(const S *mu, const S *RS, const S *opacity, int64_t n, const double o[3], const double R[9],
                  double fx, double fy, double cx, double cy, int64_t W, int64_t H, int32_t *rg, bool *on) {
    const double big = (double)(std::max(W, H) * 4 + 10), margin = 1.0;
    at::parallel_for(0, n, 1024, [&](int64_t r0, int64_t r1) {
        for (int64_t r = r0; r < r1; ++r) {
            double m[3], A[3][3], Sig[3][3];
            for (int k = 0; k < 3; ++k)  // camera coordinates (columns of Rcv are the camera axes)
                m[k] = ((double)mu[r * 3] - o[0]) * R[0 * 3 + k] + ((double)mu[r * 3 + 1] - o[1]) * R[1 * 3 + k] +
                       ((double)mu[r * 3 + 2] - o[2]) * R[2 * 3 + k];
            for (int k = 0; k < 3; ++k)
                for (int j = 0; j < 3; ++j)
                    A[k][j] = R[0 * 3 + k] * (double)RS[r * 9 + 0 * 3 + j] + R[1 * 3 + k] * (double)RS[r * 9 + 1 * 3 + j] +
                              R[2 * 3 + k] * (double)RS[r * 9 + 2 * 3 + j];
            for (int k = 0; k < 3; ++k)
                for (int l = 0; l < 3; ++l) Sig[k][l] = A[k][0] * A[l][0] + A[k][1] * A[l][1] + A[k][2] * A[l][2];
            const double op = std::max((double)opacity[r], ALPHA_THRESHOLD);
            const double k2 = 2.0 * std::log(op / ALPHA_THRESHOLD) * (1.0 + 1e-3) + 1e-6;
            const double Z = m[2], a = Z * Z - k2 * Sig[2][2];
            bool full = a <= 1e-12;
            const double aa = full ? 1.0 : a;
            double lo[2], hi[2];
            for (int ax = 0; ax < 2; ++ax) {
                const double P = m[ax], f = ax ? fy : fx, c = ax ? cy : cx;
                const double b = P * Z - k2 * Sig[ax][2], cc = P * P - k2 * Sig[ax][ax];
                const double disc = b * b - a * cc;
                full |= disc < 0;
                const double sq = std::sqrt(std::max(disc, 0.0));
                lo[ax] = f * ((b - sq) / aa) + c - margin;
                hi[ax] = f * ((b + sq) / aa) + c + margin;
            }
            for (int ax = 0; ax < 2; ++ax) {
                if (full) { lo[ax] = -big; hi[ax] = big; }
                lo[ax] = std::min(std::max(lo[ax], -big), big);
                hi[ax] = std::min(std::max(hi[ax], -big), big);
            }
            const int64_t lim[2] = {W, H};
            int32_t *q = rg + r * 4;
            for (int ax = 0; ax < 2; ++ax) {
                q[2 * ax] = (int32_t)std::min<int64_t>(std::max<int64_t>((int64_t)std::ceil(lo[ax] - 0.5), 0), lim[ax] - 1);
                q[2 * ax + 1] = (int32_t)std::min<int64_t>(std::max<int64_t>((int64_t)std::floor(hi[ax] - 0.5), -1), lim[ax] - 1);
            }
            on[r] = q[1] >= q[0] && q[3] >= q[2] && hi[0] >= 0.5 && lo[0] <= W - 0.5 && hi[1] >= 0.5 && lo[1] <= H - 0.5;
        }
    });
}

}  // namespace

std::vector<torch::Tensor> ellipsoid_ranges(torch::Tensor means, torch::Tensor RS, torch::Tensor opacity,
                                            torch::Tensor origin, torch::Tensor rot, double fx, double fy, double cx,
                                            double cy, int64_t W, int64_t H) {
    const int64_t n = means.size(0);
    TORCH_CHECK(means.dim() == 2 && means.size(1) == 3 && RS.numel() == n * 9 && opacity.numel() == n,
                "means [n,3], RS [n,3,3] or [n,9], opacity [n]");
    for (const auto *t : {&means, &RS, &opacity})
        TORCH_CHECK(t->device().is_cpu() && t->scalar_type() == means.scalar_type() && t->is_contiguous(),
                    "means, RS, opacity: contiguous CPU tensors of one dtype");
    const auto o64 = origin.to(torch::kDouble).contiguous(), R64 = rot.to(torch::kDouble).contiguous();
    TORCH_CHECK(o64.numel() == 3 && R64.numel() == 9, "origin [3], rotation [3,3]");
    auto ranges = torch::empty({n, 4}, torch::kInt), on = torch::empty({n}, torch::kBool);
    AT_DISPATCH_FLOATING_TYPES(means.scalar_type(), "ellipsoid_ranges_cpu", [&] {
        pixel_ranges<scalar_t>(means.data_ptr<scalar_t>(), RS.data_ptr<scalar_t>(), opacity.data_ptr<scalar_t>(), n,
                               o64.data_ptr<double>(), R64.data_ptr<double>(), fx, fy, cx, cy, W, H,
                               ranges.data_ptr<int32_t>(), on.data_ptr<bool>());
    });
    return {ranges, on};
}

std::vector<torch::Tensor> expand_tiles(torch::Tensor ranges, torch::Tensor onscreen, int64_t tile, int64_t tiles_x,
                                        int64_t tiles_y) {
    const int64_t n = ranges.size(0);
    TORCH_CHECK(ranges.dim() == 2 && ranges.size(1) == 4 && onscreen.numel() == n && tile >= 1,
                "ranges [n,4] (x0, x1, y0, y1) in pixels (tile = 16) or tiles (tile = 1), onscreen [n]");
    const auto rg = ranges.to(torch::kInt).contiguous();
    const auto on = onscreen.to(torch::kBool).contiguous();
    return expand(rg.data_ptr<int32_t>(), on.data_ptr<bool>(), n, tiles_x, tiles_y, (int32_t)tile);
}

}  // namespace plenoci_cpu
