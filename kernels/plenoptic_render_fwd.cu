// One-pass 3DGUT eval3d render of C cameras with closed-form plenoptic derivatives (PlenoCI paper, eq. 2 and
// supplementary A). Wrapper: plenoci_ns/render/cuda.py (render_cuda_batch); pure-PyTorch twin:
// plenoci_ns/render/reference.py.
//
// The per-tile lists are gsplat 1.5.3's (isect_tiles + isect_offset_encode over fully_fused_projection_with_ut, or
// the reference's exact lists in the same layout): flatten_ids hold c * N + g (camera c, Gaussian g), depth-sorted
// within each (camera, tile), tile_offsets [C, tiles_y, tiles_x] the start of each range (end: the next start, or
// n_isects for the last one). Per pixel ray (o_c, d) of camera c, Gaussians front to back:
//   g = M d, grd = g / |g|, gro = M (o - mu), beta = -0.5 |grd x gro|^2, alpha = min(0.999, opacity exp(beta)),
//   skip alpha < 1/255, stop before T (1 - alpha) <= 1e-4 (gsplat's RasterizeToPixelsFromWorld3DGSFwd.cu);
//   L   += c alpha T
//   L_* += alpha T ((c)_* + c (beta_* [alpha unclamped] - S_*)),  S_* += a'_* / (1 - alpha),  a'_* = alpha beta_*
//   beta_o = -M^T perp, beta_d = (gro . grd) / |g| M^T perp, perp = gro - (gro . grd) grd
// and at the end L += T bg, L_* -= bg T S_*.
//
// Rays and tangent bases are computed here from the camera (gsplat's PerfectPinhole model: pixel centres at +0.5):
// d = normalize(Rcv ((j + .5 - cx) / fx, (i + .5 - cy) / fy, 1)); tangent "camera": u, v = the camera's right and
// up axes projected orthogonally to d and Gram-Schmidt-orthonormalised; "angular": dd/dphi, dd/dtheta of
// d = (cos th cos ph, cos th sin ph, sin th) (plenoci_ns/render/camera.py: tangent_basis).
//
// Outputs per camera and pixel: rgb[3], alpha, depth_acc (sum w tau), depthz_acc (sum w z), dominant Gaussian g and
// its weight, features[FDIM], dL[15] (channel-major: c*5 + {x,y,z,u,v}), the number of contributing Gaussians and
// (optional) the tangent basis [2,3].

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
constexpr int CAM_STRIDE = 16;  // Rcv (row-major 3x3, camera -> world, OpenCV axes), origin[3], fx, fy, cx, cy

template <bool DERIV, int FDIM>
__global__ void __launch_bounds__(BLOCK) render_fwd_kernel(
    const int N, const int n_tiles_x, const int n_tiles_y, const int W, const int H, const int n_isects,
    const int tangent_mode,                    // 0 camera, 1 angular
    const int32_t *__restrict__ tile_offsets,  // [C, tiles_y, tiles_x] range starts
    const int32_t *__restrict__ flatten_ids,   // [n_isects] c * N + g
    const float *__restrict__ cams,            // [C, 16]
    const float *__restrict__ means,           // [N, 3]
    const float *__restrict__ M,               // [N, 9] row-major S^-1 R^T
    const float *__restrict__ opacity,         // [N]
    const float *__restrict__ colors,          // [C * N, 3]
    const float *__restrict__ dc_do,           // [C * N, 9] (colour, xyz) or nullptr
    const float *__restrict__ zc,              // [C * N] camera depth of the centre
    const float *__restrict__ feats,           // [N, FDIM] or nullptr
    const float *__restrict__ bg,              // [3]
    float *__restrict__ out_rgb,               // [C, H, W, 3]
    float *__restrict__ out_alpha,             // [C, H, W]
    float *__restrict__ out_depth,             // [C, H, W]
    float *__restrict__ out_depthz,            // [C, H, W]
    int32_t *__restrict__ out_dom,             // [C, H, W] Gaussian index g, -1 where none
    float *__restrict__ out_dom_w,             // [C, H, W]
    float *__restrict__ out_feat,              // [C, H, W, FDIM]
    float *__restrict__ out_dL,                // [C, H, W, 15]
    int32_t *__restrict__ out_count,           // [C, H, W]
    float *__restrict__ out_basis              // [C, H, W, 6] or nullptr
) {
    const int cam = blockIdx.z;
    const int tx = blockIdx.x, ty = blockIdx.y;
    const int tile = (cam * n_tiles_y + ty) * n_tiles_x + tx;
    const int n_tiles_all = (int)gridDim.z * n_tiles_y * n_tiles_x;
    const int j = tx * TILE + threadIdx.x;
    const int i = ty * TILE + threadIdx.y;
    const int tr = threadIdx.y * TILE + threadIdx.x;
    const bool inside = (i < H) && (j < W);
    const int64_t pix = (int64_t)cam * H * W + (inside ? i * W + j : 0);

    __shared__ float s_M[BLOCK][9];
    __shared__ float s_gro[BLOCK][3];
    __shared__ float s_col[BLOCK][3];
    __shared__ float s_op[BLOCK];
    __shared__ float s_z[BLOCK];
    __shared__ int32_t s_gid[BLOCK];
    __shared__ float s_dc[DERIV ? BLOCK : 1][9];
    __shared__ float s_f[FDIM > 0 ? BLOCK : 1][FDIM > 0 ? FDIM : 1];

    const float *cp = cams + cam * CAM_STRIDE;
    float R[9];
#pragma unroll
    for (int k = 0; k < 9; ++k) R[k] = cp[k];
    const float ox = cp[9], oy = cp[10], oz = cp[11];
    const float fx = cp[12], fy = cp[13], cx = cp[14], cy = cp[15];

    // ray through the pixel centre (camera.ray_directions)
    float d[3];
    {
        const float xc = ((float)j + 0.5f - cx) / fx, yc = ((float)i + 0.5f - cy) / fy;
        const float inv = rsqrtf(xc * xc + yc * yc + 1.f);
        const float a = xc * inv, b = yc * inv, c = inv;
#pragma unroll
        for (int k = 0; k < 3; ++k) d[k] = R[3 * k] * a + R[3 * k + 1] * b + R[3 * k + 2] * c;
    }
    float u[3] = {0.f, 0.f, 0.f}, v[3] = {0.f, 0.f, 0.f};
    if (DERIV || out_basis != nullptr) {
        if (tangent_mode == 0) {
            // camera right (OpenGL x = OpenCV x) and up (OpenGL y = -OpenCV y) axes
            const float ex[3] = {R[0], R[3], R[6]};
            const float ey[3] = {-R[1], -R[4], -R[7]};
            const float dx = ex[0] * d[0] + ex[1] * d[1] + ex[2] * d[2];
            float n2 = 0.f;
#pragma unroll
            for (int k = 0; k < 3; ++k) { u[k] = ex[k] - dx * d[k]; n2 += u[k] * u[k]; }
            float inv = rsqrtf(n2);
#pragma unroll
            for (int k = 0; k < 3; ++k) u[k] *= inv;
            const float dy = ey[0] * d[0] + ey[1] * d[1] + ey[2] * d[2];
#pragma unroll
            for (int k = 0; k < 3; ++k) v[k] = ey[k] - dy * d[k];
            const float vu = v[0] * u[0] + v[1] * u[1] + v[2] * u[2];
            n2 = 0.f;
#pragma unroll
            for (int k = 0; k < 3; ++k) { v[k] -= vu * u[k]; n2 += v[k] * v[k]; }
            inv = rsqrtf(n2);
#pragma unroll
            for (int k = 0; k < 3; ++k) v[k] *= inv;
        } else {
            const float phi = atan2f(d[1], d[0]);
            const float th = asinf(fminf(1.f, fmaxf(-1.f, d[2])));
            const float sp = sinf(phi), cph = cosf(phi), st = sinf(th), ct = cosf(th);
            u[0] = -sp * ct; u[1] = cph * ct; u[2] = 0.f;
            v[0] = -cph * st; v[1] = -sp * st; v[2] = ct;
        }
        if (inside && out_basis != nullptr) {
#pragma unroll
            for (int k = 0; k < 3; ++k) { out_basis[pix * 6 + k] = u[k]; out_basis[pix * 6 + 3 + k] = v[k]; }
        }
    }

    float T = 1.f;
    float rgb[3] = {0.f, 0.f, 0.f};
    float depth = 0.f, depthz = 0.f, dom_w = 0.f;
    int32_t dom = -1;
    int32_t count = 0;
    float facc[FDIM > 0 ? FDIM : 1];
#pragma unroll
    for (int k = 0; k < (FDIM > 0 ? FDIM : 1); ++k) facc[k] = 0.f;
    float S[5] = {0.f, 0.f, 0.f, 0.f, 0.f};
    float dL[15];
#pragma unroll
    for (int k = 0; k < 15; ++k) dL[k] = 0.f;

    bool done = !inside;
    const int start = tile_offsets[tile];
    const int end = (tile == n_tiles_all - 1) ? n_isects : tile_offsets[tile + 1];
    const int n_batches = (end - start + BLOCK - 1) / BLOCK;

    for (int b = 0; b < n_batches; ++b) {
        if (__syncthreads_count(done) >= BLOCK) break;
        const int idx = start + b * BLOCK + tr;
        if (idx < end) {
            const int32_t fid = flatten_ids[idx];
            const int32_t g = fid - cam * N;
            s_gid[tr] = g;
            float m[9];
#pragma unroll
            for (int k = 0; k < 9; ++k) { m[k] = M[(int64_t)g * 9 + k]; s_M[tr][k] = m[k]; }
            const float px = ox - means[(int64_t)g * 3], py = oy - means[(int64_t)g * 3 + 1],
                        pz = oz - means[(int64_t)g * 3 + 2];
#pragma unroll
            for (int k = 0; k < 3; ++k) {
                s_gro[tr][k] = m[3 * k] * px + m[3 * k + 1] * py + m[3 * k + 2] * pz;
                s_col[tr][k] = colors[(int64_t)fid * 3 + k];
            }
            s_op[tr] = opacity[g];
            s_z[tr] = zc[fid];
            if (DERIV) {
#pragma unroll
                for (int k = 0; k < 9; ++k) s_dc[tr][k] = dc_do[(int64_t)fid * 9 + k];
            }
            if (FDIM > 0) {
#pragma unroll
                for (int k = 0; k < FDIM; ++k) s_f[tr][k] = feats[(int64_t)g * FDIM + k];
            }
        }
        __syncthreads();
        const int bs = min(BLOCK, end - (start + b * BLOCK));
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
            if (w > dom_w) { dom_w = w; dom = s_gid[t]; }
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
                    const float wc = w * col[c];
#pragma unroll
                    for (int k = 0; k < 5; ++k) {
                        float term = wc * (B[k] - S[k]);
                        if (k < 3) term += w * s_dc[t][c * 3 + k];
                        dL[c * 5 + k] += term;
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
    out_dom[pix] = dom;
    out_dom_w[pix] = dom_w;
    out_count[pix] = count;
    if (FDIM > 0) {
#pragma unroll
        for (int k = 0; k < FDIM; ++k) out_feat[pix * FDIM + k] = facc[k];
    }
    if (DERIV) {
#pragma unroll
        for (int c = 0; c < 3; ++c) {
#pragma unroll
            for (int k = 0; k < 5; ++k) out_dL[pix * 15 + c * 5 + k] = dL[c * 5 + k] - bgc[c] * T * S[k];
        }
    }
}

#define CHECK_F32(x) TORCH_CHECK((x).is_cuda() && (x).scalar_type() == at::kFloat && (x).is_contiguous(), #x " must be a contiguous float32 CUDA tensor")
#define CHECK_I32(x) TORCH_CHECK((x).is_cuda() && (x).scalar_type() == at::kInt && (x).is_contiguous(), #x " must be a contiguous int32 CUDA tensor")

std::vector<torch::Tensor> render_fwd(
    torch::Tensor tile_offsets, torch::Tensor flatten_ids, int64_t n_tiles_x, int64_t n_tiles_y, int64_t W, int64_t H,
    torch::Tensor cams, torch::Tensor means, torch::Tensor M, torch::Tensor opacity, torch::Tensor colors,
    torch::Tensor dc_do, torch::Tensor zc, torch::Tensor feats, torch::Tensor bg, bool derivatives, int64_t fdim,
    int64_t tangent_mode, bool want_basis) {
    CHECK_F32(cams); CHECK_F32(means); CHECK_F32(M); CHECK_F32(opacity); CHECK_F32(colors); CHECK_F32(zc);
    CHECK_F32(bg); CHECK_I32(tile_offsets); CHECK_I32(flatten_ids);
    TORCH_CHECK(fdim == 0 || fdim == 8 || fdim == 16, "fdim must be 0, 8 or 16 (pad features)");
    TORCH_CHECK(tangent_mode == 0 || tangent_mode == 1, "tangent_mode must be 0 (camera) or 1 (angular)");
    const int64_t C = cams.size(0), N = means.size(0);
    TORCH_CHECK(cams.size(1) == 16, "cams must be [C, 16]");
    TORCH_CHECK(tile_offsets.numel() == C * n_tiles_x * n_tiles_y, "tile_offsets must be [C, tiles_y, tiles_x]");
    TORCH_CHECK(colors.size(0) == C * N && zc.numel() == C * N, "colors / zc must have C * N rows");
    TORCH_CHECK(C * N < (int64_t)INT32_MAX && flatten_ids.numel() < (int64_t)INT32_MAX, "too many Gaussians x cameras");
    if (derivatives) { CHECK_F32(dc_do); TORCH_CHECK(dc_do.size(0) == C * N, "dc_do must have C * N rows"); }
    if (fdim > 0) { CHECK_F32(feats); TORCH_CHECK(feats.size(0) == N && feats.size(1) == fdim, "feats must be [N, fdim]"); }
    auto fopt = M.options();
    auto iopt = M.options().dtype(at::kInt);
    auto rgb = torch::empty({C, H, W, 3}, fopt);
    auto alpha = torch::empty({C, H, W}, fopt);
    auto depth = torch::empty({C, H, W}, fopt);
    auto depthz = torch::empty({C, H, W}, fopt);
    auto dom = torch::empty({C, H, W}, iopt);
    auto dom_w = torch::empty({C, H, W}, fopt);
    auto feat_out = torch::empty({fdim > 0 ? C : 1, fdim > 0 ? H : 1, fdim > 0 ? W : 1, fdim > 0 ? fdim : 1}, fopt);
    auto dL = torch::empty({derivatives ? C : 1, derivatives ? H : 1, derivatives ? W : 1, 15}, fopt);
    auto count = torch::empty({C, H, W}, iopt);
    auto basis = torch::empty({want_basis ? C : 1, want_basis ? H : 1, want_basis ? W : 1, 6}, fopt);
    if (C == 0 || H == 0 || W == 0) return {rgb, alpha, depth, depthz, dom, dom_w, feat_out, dL, count, basis};
    dim3 grid((unsigned)n_tiles_x, (unsigned)n_tiles_y, (unsigned)C);
    dim3 block(TILE, TILE, 1);
    auto stream = c10::cuda::getCurrentCUDAStream();
    const int n_isects = (int)flatten_ids.numel();
#define LAUNCH(DV, FD)                                                                                            \
    render_fwd_kernel<DV, FD><<<grid, block, 0, stream>>>(                                                       \
        (int)N, (int)n_tiles_x, (int)n_tiles_y, (int)W, (int)H, n_isects, (int)tangent_mode,                     \
        tile_offsets.data_ptr<int32_t>(), flatten_ids.data_ptr<int32_t>(), cams.data_ptr<float>(),              \
        means.data_ptr<float>(), M.data_ptr<float>(), opacity.data_ptr<float>(), colors.data_ptr<float>(),      \
        DV ? dc_do.data_ptr<float>() : nullptr, zc.data_ptr<float>(), FD ? feats.data_ptr<float>() : nullptr,    \
        bg.data_ptr<float>(), rgb.data_ptr<float>(), alpha.data_ptr<float>(), depth.data_ptr<float>(),           \
        depthz.data_ptr<float>(), dom.data_ptr<int32_t>(), dom_w.data_ptr<float>(), feat_out.data_ptr<float>(),  \
        dL.data_ptr<float>(), count.data_ptr<int32_t>(), want_basis ? basis.data_ptr<float>() : nullptr)
    if (derivatives) {
        if (fdim == 0) LAUNCH(true, 0); else if (fdim == 8) LAUNCH(true, 8); else LAUNCH(true, 16);
    } else {
        if (fdim == 0) LAUNCH(false, 0); else if (fdim == 8) LAUNCH(false, 8); else LAUNCH(false, 16);
    }
#undef LAUNCH
    C10_CUDA_KERNEL_LAUNCH_CHECK();
    return {rgb, alpha, depth, depthz, dom, dom_w, feat_out, dL, count, basis};
}

}  // namespace plenoci
