// CPU backward pass of the blend (rgb, alpha, depth and depth_z accumulators, feature channels) w.r.t. the per-row
// rasteriser inputs M = S^-1 R^T, gro = M (o - mu), opacity, colours, camera depth z and features; autograd takes
// them through the PyTorch pre-pass (prepare_view) to means, quats, scales, opacities, SH and features.
//
// Per pixel, contributors i (front to back, as saved by render_fwd), w_i = alpha_i T_i, T_f the final transmittance:
//   v_i = gC . c_i + gD tau_i + gZ z_i + gF . f_i          (gX the upstream gradient of output X at this pixel)
//   dLoss/dalpha_i = T_i v_i - (sum_{k>i} w_k v_k + T_f (gC . bg - gA)) / (1 - alpha_i)
// evaluated back to front (gsplat-style), then by the chain rule through alpha = min(0.999, o ex), ex = exp(-d2 / 2)
// (saved by the forward per pair), d2 = |grd x gro|^2 = |gro|^2 - (gro . g)^2 / |g|^2 (grd = g / |g|, g = M d):
//   d d2 / d gro = 2 perp,  d d2 / d g = -2 (gro . g) / |g|^2 perp,  perp = gro - (gro . g) / |g|^2 g,
// and tau = -(gro . g) / |g|^2: no square root, exponential or cross product per pair. Each tile's per-row
// inputs are gathered once into a pack. Gradients are accumulated in float64 per tile, indexed by the position in
// the tile's list (the forward saves positions: a dense, cache-resident buffer instead of scattered
// writes to rows), added to a per-thread buffer at the end of the tile, and the per-thread buffers are reduced in
// thread order; tiles go to threads round-robin (static schedule), so a run is deterministic for a given number of
// threads.

#include "common.h"

#include <omp.h>

#include <mutex>

namespace plenoci_cpu {

// The backward's per-thread gradient buffers (one set for both dtypes: they are float64), kept between calls.
std::vector<std::vector<double>> &grad_buffers() {
    static std::vector<std::vector<double>> b;
    return b;
}

std::mutex &grad_mutex() {
    static std::mutex m;
    return m;
}

// Bytes the kept gradient buffers hold (capacity), and freeing them (returns the bytes freed).
int64_t bwd_buffer_bytes() {
    std::lock_guard<std::mutex> lock(grad_mutex());
    int64_t n = 0;
    for (const auto &v : grad_buffers()) n += (int64_t)(v.capacity() * sizeof(double));
    return n;
}

int64_t release_bwd_buffers() {
    std::lock_guard<std::mutex> lock(grad_mutex());
    int64_t n = 0;
    for (const auto &v : grad_buffers()) n += (int64_t)(v.capacity() * sizeof(double));
    std::vector<std::vector<double>>().swap(grad_buffers());
    return n;
}

template <typename scalar_t>
std::vector<torch::Tensor> render_bwd_impl(
    const torch::Tensor &pair_pos, const torch::Tensor &pair_ex, const torch::Tensor &pix_offsets, const torch::Tensor &tile_offsets,
    const torch::Tensor &flatten_ids, int64_t tiles_x, int64_t tiles_y, int64_t W, int64_t H, const torch::Tensor &M, const torch::Tensor &gro, const torch::Tensor &opacity,
    const torch::Tensor &colors, const torch::Tensor &zc, const torch::Tensor &feats, const torch::Tensor &dirs,
    const torch::Tensor &bg, const torch::Tensor &g_rgb, const torch::Tensor &g_alpha, const torch::Tensor &g_depth,
    const torch::Tensor &g_depthz, const torch::Tensor &g_feat) {
    using S = scalar_t;
    using V4 = typename Vec4<S>::type;
    const int64_t n = M.size(0);
    const int64_t F = feats.dim() == 2 ? feats.size(1) : 0;
    // per-row gradient layout: M[9], gro[3], opacity, colors[3], z, feats[F], then bg[3] once at the end
    const int64_t G = 9 + 3 + 1 + 3 + 1 + F;
    const int nt = threads();
    // per-thread float64 gradient buffers [n * G + 3], kept from call to call (a fresh 2.7 MB per thread and call at
    // 160x120/20k was hundreds of page faults per training step); guarded by a mutex; release_bwd_buffers frees them
    std::vector<std::vector<double>> &buf = grad_buffers();
    std::lock_guard<std::mutex> buf_lock(grad_mutex());
    if ((int)buf.size() < nt) buf.resize(nt);
    int team = 1;

    const int32_t *ppos = pair_pos.data_ptr<int32_t>();
    const S *pex = pair_ex.data_ptr<S>();
    const int64_t *toff = tile_offsets.data_ptr<int64_t>(), *fid = flatten_ids.data_ptr<int64_t>();
    const int64_t *po = pix_offsets.data_ptr<int64_t>();
    const S *pM = M.data_ptr<S>(), *pgro = gro.data_ptr<S>(), *pop = opacity.data_ptr<S>();
    const S *pcol = colors.data_ptr<S>(), *pz = zc.data_ptr<S>(), *pf = F ? feats.data_ptr<S>() : nullptr;
    const S *pdir = dirs.data_ptr<S>();
    const S bgc[3] = {bg.data_ptr<S>()[0], bg.data_ptr<S>()[1], bg.data_ptr<S>()[2]};
    const S *gC = g_rgb.data_ptr<S>(), *gA = g_alpha.data_ptr<S>(), *gD = g_depth.data_ptr<S>();
    const S *gZ = g_depthz.data_ptr<S>(), *gF = F ? g_feat.data_ptr<S>() : nullptr;
    const int64_t n_tiles = tiles_x * tiles_y;

#pragma omp parallel num_threads(nt)
    {
        const int tid = omp_get_thread_num();
        if (tid == 0) team = omp_get_num_threads();  // the buffers [0, team) are this call's
        std::vector<double> &acc = buf[tid];
        acc.assign(n * G + 3, 0.0);
        // per saved pair of the pixel: what does not depend on the back-to-front suffix, computed in a first pass
        // (front to back, the pairs independent of each other but for T) so that its divisions and loads overlap
        struct Rec { V4 g; S a, T, w, inv_den, s, v; };
        std::vector<Rec> rec;
        // this tile's gradients, [position in the tile list][LG]: dM's three columns (dM[a][b] at b * 4 + a), dgro
        // (lane 3 unused), colours and z, opacity, features; added into the per-row layout G at the end of the tile
        const int64_t LG = 21 + F;
        std::vector<double> loc;
        // this tile's per-row inputs, [position in the tile list]: gathered once per tile, then read from cache; M by
        // columns (Mc[b][j] = M[j][b]) and gro as 4-lane vectors (lane 3 zero), so that the per-pair arithmetic runs
        // on (x, y, z, 0) vectors with the same operations per lane as the scalar form
        struct RowIn { V4 Mc[3], o; S op, col[3], z; };
        std::vector<RowIn> pack;
        std::vector<S> fpack;  // [position][F]
#pragma omp for schedule(static, 1)
        for (int64_t t = 0; t < n_tiles; ++t) {
            const int64_t ty = t / tiles_x, tx = t % tiles_x;
            const int64_t *ids = fid + toff[t], L = toff[t + 1] - toff[t];
            loc.assign(L * LG, 0.0);
            pack.resize(L);
            fpack.resize(L * F);
            for (int64_t k = 0; k < L; ++k) {
                const int64_t r = ids[k];
                if (k + 8 < L)  // a gather from all over the row arrays: fetch ahead
                    prefetch_view_row(ids[k + 8], pM, pgro, pop, pcol, pz);
                RowIn &P = pack[k];
                const S *Mr = pM + r * 9, *gr = pgro + r * 3;
                for (int b = 0; b < 3; ++b) P.Mc[b] = V4{Mr[b], Mr[3 + b], Mr[6 + b], S(0)};
                P.o = V4{gr[0], gr[1], gr[2], S(0)};
                for (int e = 0; e < 3; ++e) P.col[e] = pcol[r * 3 + e];
                P.op = pop[r];
                P.z = pz[r];
                for (int64_t e = 0; e < F; ++e) fpack[k * F + e] = pf[r * F + e];
            }
            const int64_t i1 = std::min<int64_t>(H, (ty + 1) * TILE), j1 = std::min<int64_t>(W, (tx + 1) * TILE);
            for (int64_t i = ty * TILE; i < i1; ++i) {
                for (int64_t j = tx * TILE; j < j1; ++j) {
                    const int64_t pix = i * W + j;
                    const int32_t *lp = ppos + po[pix];
                    const S *lex = pex + po[pix];
                    const int64_t K = po[pix + 1] - po[pix];
                    const S d[3] = {pdir[pix * 3], pdir[pix * 3 + 1], pdir[pix * 3 + 2]};
                    const S gc[3] = {gC[pix * 3], gC[pix * 3 + 1], gC[pix * 3 + 2]};
                    const S gd = gD[pix], gz = gZ[pix];
                    const S *gf = F ? gF + pix * F : nullptr;
                    // forward again over the saved contributors: alpha, T, w, and g = M d, 1 / |g|^2, -tau, the
                    // pair's v
                    rec.resize(K);
                    double Tb = 1.0;  // as render_fwd.cpp: running float64 product of (1 - alpha)
                    for (int64_t q = 0; q < K; ++q) {
                        Rec &R = rec[q];
                        const RowIn &P = pack[lp[q]];
                        R.a = std::min(P.op * lex[q], (S)ALPHA_MAX);
                        R.T = (S)Tb;
                        R.w = R.a * R.T;
                        Tb *= 1.0 - (double)R.a;
                        const S *col = P.col;
                        const V4 g = P.Mc[0] * d[0] + P.Mc[1] * d[1] + P.Mc[2] * d[2];  // g = M d, lane 3 zero
                        const V4 og4 = P.o * g, gg4 = g * g;
                        const S og = og4[0] + og4[1] + og4[2];
                        const S inv_den = S(1) / (gg4[0] + gg4[1] + gg4[2]);
                        const S s = og * inv_den;  // -tau
                        S v = gc[0] * col[0] + gc[1] * col[1] + gc[2] * col[2] - gd * s + gz * P.z;
                        const S *fr = F ? &fpack[(int64_t)lp[q] * F] : nullptr;
                        for (int64_t k = 0; k < F; ++k) v += gf[k] * fr[k];
                        R.g = g;
                        R.inv_den = inv_den;
                        R.s = s;
                        R.v = v;
                    }
                    const S Tf = (S)Tb;
                    for (int c = 0; c < 3; ++c) acc[n * G + c] += (double)(Tf * gc[c]);
                    S suffix = Tf * (gc[0] * bgc[0] + gc[1] * bgc[1] + gc[2] * bgc[2] - gA[pix]);
                    const V4 gcz = {gc[0], gc[1], gc[2], gz};
                    for (int64_t q = K - 1; q >= 0; --q) {
                        const RowIn &P = pack[lp[q]];
                        const Rec &R = rec[q];
                        const V4 o = P.o, g = R.g;
                        const S inv_den = R.inv_den, s = R.s, v = R.v;
                        const S da = R.T * v - suffix / (S(1) - R.a);
                        suffix += R.w * v;
                        double *gr = &loc[(int64_t)lp[q] * LG];
                        // colours and z, features
                        add_f64(gr + 16, R.w * gcz);
                        for (int64_t k = 0; k < F; ++k) gr[21 + k] += (double)(R.w * gf[k]);
                        // depth: tau = -(o . g) / |g|^2
                        const S dtau = R.w * gd;
                        V4 dgo = (-dtau * g) * inv_den;
                        V4 dg = (dtau * inv_den) * ((S(2) * s) * g - o);
                        // alpha = min(0.999, o ex); torch's clamp_max passes the gradient where araw <= max
                        const S araw = P.op * lex[q];
                        if (araw <= (S)ALPHA_MAX) {
                            gr[20] += (double)(da * lex[q]);
                            const S k2 = S(2) * (S(-0.5) * da * araw);  // 2 dLoss/d d2
                            const V4 perp = o - s * g;
                            dgo += k2 * perp;
                            dg -= (k2 * s) * perp;
                        }
                        add_f64(gr + 12, dgo);
                        for (int b = 0; b < 3; ++b) add_f64(gr + 4 * b, dg * d[b]);
                    }
                }
            }
            for (int64_t k = 0; k < L; ++k) {  // the tile's sums into this thread's per-row buffer
                if (k + 8 < L) {
                    const double *dp = &acc[ids[k + 8] * G];
                    for (int64_t e = 0; e < G; e += 8) __builtin_prefetch(dp + e, 1);
                    __builtin_prefetch(dp + G - 1, 1);
                }
                const double *src = &loc[k * LG];
                double *dst = &acc[ids[k] * G];
                for (int a = 0; a < 3; ++a)
                    for (int b = 0; b < 3; ++b) dst[a * 3 + b] += src[b * 4 + a];
                for (int a = 0; a < 3; ++a) dst[9 + a] += src[12 + a];
                dst[12] += src[20];
                for (int c = 0; c < 4; ++c) dst[13 + c] += src[16 + c];
                for (int64_t e = 0; e < F; ++e) dst[17 + e] += src[21 + e];
            }
        }
    }
    // reduce the per-thread buffers into the first one, in thread order (deterministic)
    std::vector<double> &tot = buf[0];
    if (team > 1)
        at::parallel_for(0, n * G + 3, 4096, [&](int64_t a, int64_t b) {
            for (int th = 1; th < team; ++th) {
                const double *src = buf[th].data();
                for (int64_t k = a; k < b; ++k) tot[k] += src[k];
            }
        });
    auto fopt = M.options();
    auto dM = torch::empty({n, 9}, fopt), dgro = torch::empty({n, 3}, fopt), dop = torch::empty({n}, fopt);
    auto dcol = torch::empty({n, 3}, fopt), dz = torch::empty({n}, fopt), df = torch::empty({n, F}, fopt);
    auto dbg = torch::empty({3}, fopt);
    S *a = dM.data_ptr<S>(), *b = dgro.data_ptr<S>(), *c = dop.data_ptr<S>(), *e = dcol.data_ptr<S>();
    S *z = dz.data_ptr<S>(), *f = F ? df.data_ptr<S>() : nullptr;
    at::parallel_for(0, n, 1024, [&](int64_t r0, int64_t r1) {
        for (int64_t r = r0; r < r1; ++r) {
            const double *g = &tot[r * G];
            for (int k = 0; k < 9; ++k) a[r * 9 + k] = (S)g[k];
            for (int k = 0; k < 3; ++k) { b[r * 3 + k] = (S)g[9 + k]; e[r * 3 + k] = (S)g[13 + k]; }
            c[r] = (S)g[12];
            z[r] = (S)g[16];
            for (int64_t k = 0; k < F; ++k) f[r * F + k] = (S)g[17 + k];
        }
    });
    for (int k = 0; k < 3; ++k) dbg.data_ptr<S>()[k] = (S)tot[n * G + k];
    return {dM, dgro, dop, dcol, dz, df, dbg};
}

std::vector<torch::Tensor> render_bwd(torch::Tensor pair_pos, torch::Tensor pair_ex, torch::Tensor pix_offsets, torch::Tensor tile_offsets,
                                      torch::Tensor flatten_ids, int64_t tiles_x, int64_t tiles_y, int64_t W, int64_t H, torch::Tensor M, torch::Tensor gro,
                                      torch::Tensor opacity, torch::Tensor colors, torch::Tensor zc,
                                      torch::Tensor feats, torch::Tensor dirs, torch::Tensor bg, torch::Tensor g_rgb,
                                      torch::Tensor g_alpha, torch::Tensor g_depth, torch::Tensor g_depthz,
                                      torch::Tensor g_feat) {
    TORCH_CHECK(pair_pos.scalar_type() == at::kInt && pix_offsets.scalar_type() == at::kLong, "pairs int32, offsets int64");
    TORCH_CHECK(tile_offsets.scalar_type() == at::kLong && flatten_ids.scalar_type() == at::kLong &&
                tile_offsets.numel() == tiles_x * tiles_y + 1, "tile lists as the forward got them");
    TORCH_CHECK(pix_offsets.numel() == H * W + 1, "pix_offsets must have H * W + 1 entries");
    TORCH_CHECK(pair_ex.numel() == pair_pos.numel() && pair_ex.scalar_type() == M.scalar_type() && pair_ex.is_contiguous(),
                "pair_ex: one value of M's dtype per saved pair");
    const auto dt = M.scalar_type();
    for (const auto *t : {&M, &gro, &opacity, &colors, &zc, &dirs, &bg, &g_rgb, &g_alpha, &g_depth, &g_depthz})
        TORCH_CHECK(t->device().is_cpu() && t->scalar_type() == dt && t->is_contiguous(),
                    "all float inputs and gradients must be contiguous CPU tensors of one dtype");
    if (feats.dim() == 2) TORCH_CHECK(g_feat.scalar_type() == dt && g_feat.is_contiguous(), "g_feat must match feats");
    std::vector<torch::Tensor> out;
    AT_DISPATCH_FLOATING_TYPES(dt, "render_bwd_cpu", [&] {
        out = render_bwd_impl<scalar_t>(pair_pos, pair_ex, pix_offsets, tile_offsets, flatten_ids, tiles_x, tiles_y, W, H, M, gro, opacity, colors, zc,
                                        feats, dirs, bg, g_rgb, g_alpha, g_depth, g_depthz, g_feat);
    });
    return out;
}

}  // namespace plenoci_cpu
