// One-pass 3DGUT eval3d render with closed-form plenoptic derivatives (PlenoCI paper, eq. 2 and supplementary A).
//
// Per pixel ray (o, d), Gaussians front to back (the tile lists of plenoci_ns/render/intersect.py):
//   g = M d, grd = g / |g|, beta = -0.5 |grd x gro|^2, alpha = min(0.999, opacity exp(beta)),
//   skip alpha < 1/255, stop before T (1 - alpha) <= 1e-4 (gsplat's RasterizeToPixelsFromWorld3DGSFwd.cu);
//   L   += c alpha T
//   L_* += alpha T ((c)_* + c (beta_* [alpha unclamped] - S_*)),  S_* += a'_* / (1 - alpha),  a'_* = alpha beta_*
//   beta_o = -M^T perp, beta_d = (gro . grd) / |g| M^T perp, perp = gro - (gro . grd) grd
// and at the end L += T bg, L_* -= bg T S_*. The pure-PyTorch twin is plenoci_ns/render/reference.py.
//
// Outputs per pixel: rgb[3], alpha, depth_acc (sum w tau), depthz_acc (sum w z), dominant row and weight,
// features[FDIM], dL[15] (channel-major: c*5 + {x,y,z,u,v}), and the number of contributing Gaussians.

#include <cuda_runtime.h>
#include <torch/extension.h>
#include <c10/cuda/CUDAStream.h>
#include <c10/cuda/CUDAException.h>

namespace plenoci {

constexpr int TILE = 16;
constexpr int BLOCK = TILE * TILE;
constexpr float ALPHA_THRESHOLD = 1.f / 255.f;
constexpr float ALPHA_MAX = 0.999f;
constexpr float T_MIN = 1e-4f;

template <bool DERIV, int FDIM>
__global__ void __launch_bounds__(BLOCK) render_fwd_kernel(
    const int n_tiles_x, const int W, const int H,
    const int64_t *__restrict__ tile_offsets,  // [n_tiles + 1]
    const int32_t *__restrict__ flatten_ids,   // [n_isects] rows of the prepared view
    const float *__restrict__ M,               // [n, 9] row-major S^-1 R^T
    const float *__restrict__ gro,             // [n, 3] M (o - mu)
    const float *__restrict__ opacity,         // [n]
    const float *__restrict__ colors,          // [n, 3]
    const float *__restrict__ dc_do,           // [n, 9] (c, xyz) or nullptr
    const float *__restrict__ zc,              // [n] camera depth of the centre
    const float *__restrict__ feats,           // [n, FDIM] or nullptr
    const float *__restrict__ dirs,            // [H, W, 3] unit ray directions
    const float *__restrict__ basis,           // [H, W, 2, 3] (u, v) or nullptr
    const float *__restrict__ bg,              // [3]
    float *__restrict__ out_rgb,               // [H, W, 3]
    float *__restrict__ out_alpha,             // [H, W]
    float *__restrict__ out_depth,             // [H, W]
    float *__restrict__ out_depthz,            // [H, W]
    int32_t *__restrict__ out_dom_row,         // [H, W]
    float *__restrict__ out_dom_w,             // [H, W]
    float *__restrict__ out_feat,              // [H, W, FDIM]
    float *__restrict__ out_dL,                // [H, W, 15]
    int32_t *__restrict__ out_count            // [H, W] contributing Gaussians
) {
    const int tx = blockIdx.x, ty = blockIdx.y;
    const int tile = ty * n_tiles_x + tx;
    const int j = tx * TILE + threadIdx.x;
    const int i = ty * TILE + threadIdx.y;
    const int tr = threadIdx.y * TILE + threadIdx.x;
    const bool inside = (i < H) && (j < W);
    const int pix = inside ? i * W + j : 0;

    __shared__ float s_M[BLOCK][9];
    __shared__ float s_gro[BLOCK][3];
    __shared__ float s_col[BLOCK][3];
    __shared__ float s_op[BLOCK];
    __shared__ float s_z[BLOCK];
    __shared__ int32_t s_row[BLOCK];
    __shared__ float s_dc[DERIV ? BLOCK : 1][9];
    __shared__ float s_f[FDIM > 0 ? BLOCK : 1][FDIM > 0 ? FDIM : 1];

    float d[3] = {0.f, 0.f, 1.f}, u[3] = {0.f, 0.f, 0.f}, v[3] = {0.f, 0.f, 0.f};
    if (inside) {
#pragma unroll
        for (int k = 0; k < 3; ++k) d[k] = dirs[pix * 3 + k];
        if (DERIV) {
#pragma unroll
            for (int k = 0; k < 3; ++k) { u[k] = basis[pix * 6 + k]; v[k] = basis[pix * 6 + 3 + k]; }
        }
    }

    float T = 1.f;
    float rgb[3] = {0.f, 0.f, 0.f};
    float depth = 0.f, depthz = 0.f, dom_w = 0.f;
    int32_t dom_row = -1;
    int32_t count = 0;
    float facc[FDIM > 0 ? FDIM : 1];
#pragma unroll
    for (int k = 0; k < (FDIM > 0 ? FDIM : 1); ++k) facc[k] = 0.f;
    float S[5] = {0.f, 0.f, 0.f, 0.f, 0.f};
    float dL[15];
#pragma unroll
    for (int k = 0; k < 15; ++k) dL[k] = 0.f;

    bool done = !inside;
    const int64_t start = tile_offsets[tile];
    const int64_t end = tile_offsets[tile + 1];
    const int n_batches = (int)((end - start + BLOCK - 1) / BLOCK);

    for (int b = 0; b < n_batches; ++b) {
        if (__syncthreads_count(done) >= BLOCK) break;
        const int64_t idx = start + (int64_t)b * BLOCK + tr;
        if (idx < end) {
            const int32_t r = flatten_ids[idx];
            s_row[tr] = r;
#pragma unroll
            for (int k = 0; k < 9; ++k) s_M[tr][k] = M[r * 9 + k];
#pragma unroll
            for (int k = 0; k < 3; ++k) { s_gro[tr][k] = gro[r * 3 + k]; s_col[tr][k] = colors[r * 3 + k]; }
            s_op[tr] = opacity[r];
            s_z[tr] = zc[r];
            if (DERIV) {
#pragma unroll
                for (int k = 0; k < 9; ++k) s_dc[tr][k] = dc_do[r * 9 + k];
            }
            if (FDIM > 0) {
#pragma unroll
                for (int k = 0; k < FDIM; ++k) s_f[tr][k] = feats[(int64_t)r * FDIM + k];
            }
        }
        __syncthreads();
        const int bs = (int)min((int64_t)BLOCK, end - (start + (int64_t)b * BLOCK));
        for (int t = 0; t < bs && !done; ++t) {
            const float *Mt = s_M[t];
            const float g0 = Mt[0] * d[0] + Mt[1] * d[1] + Mt[2] * d[2];
            const float g1 = Mt[3] * d[0] + Mt[4] * d[1] + Mt[5] * d[2];
            const float g2 = Mt[6] * d[0] + Mt[7] * d[1] + Mt[8] * d[2];
            const float gn2 = g0 * g0 + g1 * g1 + g2 * g2;
            const float inv_gn = rsqrtf(gn2);
            const float e0 = g0 * inv_gn, e1 = g1 * inv_gn, e2 = g2 * inv_gn;  // grd
            const float o0 = s_gro[t][0], o1 = s_gro[t][1], o2 = s_gro[t][2];
            const float c0 = e1 * o2 - e2 * o1, c1 = e2 * o0 - e0 * o2, c2 = e0 * o1 - e1 * o0;
            const float d2 = c0 * c0 + c1 * c1 + c2 * c2;
            const float araw = s_op[t] * __expf(-0.5f * d2);
            const float alpha = fminf(ALPHA_MAX, araw);
            if (alpha < ALPHA_THRESHOLD) continue;
            const float next_T = T * (1.f - alpha);
            if (next_T <= T_MIN) { done = true; break; }
            const float w = alpha * T;
            ++count;
            const float col0 = s_col[t][0], col1 = s_col[t][1], col2 = s_col[t][2];
            rgb[0] += w * col0; rgb[1] += w * col1; rgb[2] += w * col2;
            const float dotog = o0 * g0 + o1 * g1 + o2 * g2;
            depth += w * (-dotog / gn2);
            depthz += w * s_z[t];
            if (w > dom_w) { dom_w = w; dom_row = s_row[t]; }
            if (FDIM > 0) {
#pragma unroll
                for (int k = 0; k < FDIM; ++k) facc[k] += w * s_f[t][k];
            }
            if (DERIV) {
                const float proj = o0 * e0 + o1 * e1 + o2 * e2;
                const float p0 = o0 - proj * e0, p1 = o1 - proj * e1, p2 = o2 - proj * e2;
                // q = M^T perp
                const float q0 = Mt[0] * p0 + Mt[3] * p1 + Mt[6] * p2;
                const float q1 = Mt[1] * p0 + Mt[4] * p1 + Mt[7] * p2;
                const float q2 = Mt[2] * p0 + Mt[5] * p1 + Mt[8] * p2;
                const float sd = proj * inv_gn;
                const float unc = araw < ALPHA_MAX ? 1.f : 0.f;
                float B[5];
                B[0] = -q0 * unc; B[1] = -q1 * unc; B[2] = -q2 * unc;
                B[3] = sd * (q0 * u[0] + q1 * u[1] + q2 * u[2]) * unc;
                B[4] = sd * (q0 * v[0] + q1 * v[1] + q2 * v[2]) * unc;
                const float rr = alpha / (1.f - alpha);
                const float col[3] = {col0, col1, col2};
#pragma unroll
                for (int c = 0; c < 3; ++c) {
#pragma unroll
                    for (int k = 0; k < 5; ++k) {
                        float geo = col[c] * (B[k] - S[k]);
                        if (k < 3) geo += s_dc[t][c * 3 + k];
                        dL[c * 5 + k] += w * geo;
                    }
                }
#pragma unroll
                for (int k = 0; k < 5; ++k) S[k] += rr * B[k];
            }
            T = next_T;
        }
        __syncthreads();
    }
    if (!inside) return;
    const float bgc[3] = {bg[0], bg[1], bg[2]};
#pragma unroll
    for (int c = 0; c < 3; ++c) out_rgb[pix * 3 + c] = rgb[c] + T * bgc[c];
    out_alpha[pix] = 1.f - T;
    out_depth[pix] = depth;
    out_depthz[pix] = depthz;
    out_dom_row[pix] = dom_row;
    out_dom_w[pix] = dom_w;
    out_count[pix] = count;
    if (FDIM > 0) {
#pragma unroll
        for (int k = 0; k < FDIM; ++k) out_feat[(int64_t)pix * FDIM + k] = facc[k];
    }
    if (DERIV) {
#pragma unroll
        for (int c = 0; c < 3; ++c) {
#pragma unroll
            for (int k = 0; k < 5; ++k) out_dL[(int64_t)pix * 15 + c * 5 + k] = dL[c * 5 + k] - bgc[c] * T * S[k];
        }
    }
}

#define CHECK_F32(x) TORCH_CHECK((x).is_cuda() && (x).scalar_type() == at::kFloat && (x).is_contiguous(), #x " must be a contiguous float32 CUDA tensor")

std::vector<torch::Tensor> render_fwd(
    torch::Tensor tile_offsets, torch::Tensor flatten_ids, int64_t n_tiles_x, int64_t n_tiles_y, int64_t W, int64_t H,
    torch::Tensor M, torch::Tensor gro, torch::Tensor opacity, torch::Tensor colors, torch::Tensor dc_do,
    torch::Tensor zc, torch::Tensor feats, torch::Tensor dirs, torch::Tensor basis, torch::Tensor bg,
    bool derivatives, int64_t fdim) {
    CHECK_F32(M); CHECK_F32(gro); CHECK_F32(opacity); CHECK_F32(colors); CHECK_F32(zc); CHECK_F32(dirs); CHECK_F32(bg);
    TORCH_CHECK(tile_offsets.scalar_type() == at::kLong && tile_offsets.is_cuda(), "tile_offsets must be int64 CUDA");
    TORCH_CHECK(flatten_ids.scalar_type() == at::kInt && flatten_ids.is_cuda(), "flatten_ids must be int32 CUDA");
    TORCH_CHECK(fdim == 0 || fdim == 8 || fdim == 16, "fdim must be 0, 8 or 16 (pad features)");
    if (derivatives) { CHECK_F32(dc_do); CHECK_F32(basis); }
    if (fdim > 0) { CHECK_F32(feats); }
    auto fopt = M.options();
    auto rgb = torch::empty({H, W, 3}, fopt);
    auto alpha = torch::empty({H, W}, fopt);
    auto depth = torch::empty({H, W}, fopt);
    auto depthz = torch::empty({H, W}, fopt);
    auto dom_row = torch::empty({H, W}, M.options().dtype(at::kInt));
    auto dom_w = torch::empty({H, W}, fopt);
    auto feat_out = torch::empty({H, W, fdim > 0 ? fdim : 1}, fopt);
    auto dL = torch::empty({derivatives ? H : 1, derivatives ? W : 1, 15}, fopt);
    auto count = torch::empty({H, W}, M.options().dtype(at::kInt));
    dim3 grid((unsigned)n_tiles_x, (unsigned)n_tiles_y, 1);
    dim3 block(TILE, TILE, 1);
    auto stream = c10::cuda::getCurrentCUDAStream();
#define LAUNCH(DV, FD)                                                                                            \
    render_fwd_kernel<DV, FD><<<grid, block, 0, stream>>>(                                                       \
        (int)n_tiles_x, (int)W, (int)H, tile_offsets.data_ptr<int64_t>(), flatten_ids.data_ptr<int32_t>(),       \
        M.data_ptr<float>(), gro.data_ptr<float>(), opacity.data_ptr<float>(), colors.data_ptr<float>(),         \
        DV ? dc_do.data_ptr<float>() : nullptr, zc.data_ptr<float>(), FD ? feats.data_ptr<float>() : nullptr,    \
        dirs.data_ptr<float>(), DV ? basis.data_ptr<float>() : nullptr, bg.data_ptr<float>(),                    \
        rgb.data_ptr<float>(), alpha.data_ptr<float>(), depth.data_ptr<float>(), depthz.data_ptr<float>(),      \
        dom_row.data_ptr<int32_t>(), dom_w.data_ptr<float>(), feat_out.data_ptr<float>(), dL.data_ptr<float>(),   \
        count.data_ptr<int32_t>())
    if (derivatives) {
        if (fdim == 0) LAUNCH(true, 0); else if (fdim == 8) LAUNCH(true, 8); else LAUNCH(true, 16);
    } else {
        if (fdim == 0) LAUNCH(false, 0); else if (fdim == 8) LAUNCH(false, 8); else LAUNCH(false, 16);
    }
#undef LAUNCH
    C10_CUDA_KERNEL_LAUNCH_CHECK();
    return {rgb, alpha, depth, depthz, dom_row, dom_w, feat_out, dL, count};
}

}  // namespace plenoci

PYBIND11_MODULE(TORCH_EXTENSION_NAME, m) {
    m.def("render_fwd", &plenoci::render_fwd, "3DGUT eval3d render with plenoptic derivatives (one pass)");
}
