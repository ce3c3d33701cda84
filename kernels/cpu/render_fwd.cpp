// CPU forward pass: rgb, alpha, depth, dominant primitive, contributor count, feature channels and the 15 plenoptic
// derivative channels (paper eq. 2, supplementary A), tiles in parallel (OpenMP). Per pair, front to back:
//   L   += c alpha T
//   L_* += alpha T ((c)_* + c (beta_* [alpha unclamped] - S_*)),  S_* += alpha beta_* / (1 - alpha)
//   beta_o = -M^T perp, beta_d = (gro . grd) / |g| M^T perp, perp = gro - (gro . grd) grd
// and at the end L += T bg, L_* -= bg T S_* (reference.py module docstring). Optionally the contributing rows of
// every pixel are returned (pixel-major, as positions in the pixel's tile list, with each pair's exp(-d_perp^2 / 2))
// so that the backward pass (render_bwd.cpp) neither screens nor exponentiates again.
// Each tile's list is split into BLOCK x BLOCK pixel blocks by the rows' pixel ranges (intersect.ellipsoid_pixel_ranges:
// outside them a row cannot reach alpha >= 1/255), order kept, so a pixel screens only the rows that can reach it:
// the same pairs as screening the whole tile list, about a third of the work.

#include "common.h"

#include <omp.h>

#include <mutex>

namespace plenoci_cpu {

// One thread's staged pairs of a forward (positions in the tile list, exp(-d_perp^2 / 2)); the buffers keep their
// capacity from call to call (they grow to the largest frame rendered with pair saving; guarded by stage_mutex).
template <typename S>
struct StagedPairs {
    std::vector<int32_t> pos;
    std::vector<S> ex;
    void clear() { pos.clear(); ex.clear(); }
};

template <typename S>
std::vector<StagedPairs<S>> &staged_pairs() {
    static std::vector<StagedPairs<S>> s;
    return s;
}

template <typename S>
std::mutex &stage_mutex() {
    static std::mutex m;
    return m;
}

template <typename S>
int64_t staged_bytes(bool release) {
    std::lock_guard<std::mutex> lock(stage_mutex<S>());
    int64_t n = 0;
    for (const auto &t : staged_pairs<S>())
        n += (int64_t)(t.pos.capacity() * sizeof(int32_t) + t.ex.capacity() * sizeof(S));
    if (release) std::vector<StagedPairs<S>>().swap(staged_pairs<S>());
    return n;
}

// Bytes the kept staging buffers of both dtypes hold (capacity), and freeing them (returns the bytes freed).
int64_t fwd_buffer_bytes() { return staged_bytes<float>(false) + staged_bytes<double>(false); }
int64_t release_fwd_buffers() { return staged_bytes<float>(true) + staged_bytes<double>(true); }

// DERIVATIVES: the `derivatives` argument of render_fwd, as a template parameter so that each variant is compiled
// without the other's code in its per-pair loop
template <typename scalar_t, bool DERIVATIVES>
std::vector<torch::Tensor> render_fwd_impl(
    const torch::Tensor &tile_offsets, const torch::Tensor &flatten_ids, int64_t tiles_x, int64_t tiles_y, int64_t W,
    int64_t H, const torch::Tensor &M, const torch::Tensor &gro, const torch::Tensor &opacity,
    const torch::Tensor &colors, const torch::Tensor &dc_do, const torch::Tensor &zc, const torch::Tensor &feats,
    const torch::Tensor &dirs, const torch::Tensor &basis, const torch::Tensor &bg, const torch::Tensor &ranges,
    bool save_pairs) {
    constexpr bool derivatives = DERIVATIVES;
    using S = scalar_t;
    using V4 = typename Vec4<S>::type;
    // float32 inputs blend with alpha, tau, |g| and gro . g of the float64 screening (more accurate than their float32
    // re-evaluation, and 2 transcendentals, a division and the cross product fewer per pair); float64 inputs
    // re-evaluate them in gsplat's cross-product form (Pair::eval), as the reference's float64 blend does: the
    // screening's c - (b.d)^2 / (d^T A d) loses ~1e-16 |gro|^2 to cancellation, more than the reference's rounding.
    constexpr bool FROM_SCREEN = std::is_same_v<S, float>;
    const int64_t n = M.size(0);
    const int64_t F = feats.dim() == 2 ? feats.size(1) : 0;
    auto fopt = M.options();
    auto rgb = torch::zeros({H, W, 3}, fopt);
    auto alpha = torch::zeros({H, W}, fopt);
    auto depth = torch::zeros({H, W}, fopt);
    auto depthz = torch::zeros({H, W}, fopt);
    auto dom_row = torch::full({H, W}, -1, fopt.dtype(at::kLong));
    auto dom_w = torch::zeros({H, W}, fopt);
    auto feat_out = torch::zeros({H, W, F}, fopt);
    auto dL = torch::zeros({derivatives ? H : 0, derivatives ? W : 0, 15}, fopt);
    auto count = torch::zeros({H, W}, fopt.dtype(at::kLong));

    const int32_t *prange = ranges.numel() ? ranges.data_ptr<int32_t>() : nullptr;  // [n,4] j0, j1, i0, i1
    const Screen scr(M.data_ptr<S>(), gro.data_ptr<S>(), opacity.data_ptr<S>(), prange, n);
    const int64_t *toff = tile_offsets.data_ptr<int64_t>();
    const int64_t *fid = flatten_ids.data_ptr<int64_t>();
    const S *pM = M.data_ptr<S>(), *pgro = gro.data_ptr<S>(), *pop = opacity.data_ptr<S>();
    const S *pcol = colors.data_ptr<S>(), *pz = zc.data_ptr<S>();
    const S *pdc = derivatives ? dc_do.data_ptr<S>() : nullptr;
    const S *pf = F ? feats.data_ptr<S>() : nullptr;
    const S *pdir = dirs.data_ptr<S>(), *pbasis = derivatives ? basis.data_ptr<S>() : nullptr;
    const S bgc[3] = {bg.data_ptr<S>()[0], bg.data_ptr<S>()[1], bg.data_ptr<S>()[2]};
    S *orgb = rgb.data_ptr<S>(), *oa = alpha.data_ptr<S>(), *od = depth.data_ptr<S>(), *odz = depthz.data_ptr<S>();
    int64_t *odr = dom_row.data_ptr<int64_t>(), *ocount = count.data_ptr<int64_t>();
    S *odw = dom_w.data_ptr<S>(), *of = feat_out.data_ptr<S>(), *odL = derivatives ? dL.data_ptr<S>() : nullptr;

    const int64_t n_tiles = tiles_x * tiles_y;
    // Saved pairs are staged per thread (tile after tile, in the thread's order) in buffers kept between calls, so
    // that a training step does not fault in fresh pages for them (per-tile vectors did: ~2,000 page faults and
    // ~7 ms of system time per 160x120/20k step); tile t's pairs start at stage_at[t] in thread stage_of[t]'s buffer.
    const int nt = threads();
    std::unique_lock<std::mutex> stage_lock(stage_mutex<S>(), std::defer_lock);
    std::vector<StagedPairs<S>> *stage = nullptr;
    std::vector<int32_t> stage_of(save_pairs ? n_tiles : 0);
    std::vector<int64_t> stage_at(save_pairs ? n_tiles : 0);
    if (save_pairs) {
        stage_lock.lock();
        stage = &staged_pairs<S>();
        if ((int)stage->size() < nt) stage->resize(nt);
        for (auto &s : *stage) s.clear();
    }

#pragma omp parallel num_threads(nt)
    {
        TilePack tile, packs[NBLK * NBLK];
        std::vector<int32_t> subs[NBLK * NBLK];
        std::vector<S> facc(F);
        // this tile's per-row blend inputs by position in the tile list, gathered once per tile so that the pairs
        // read them from cache: colour and depth [L][4]; M, gro, opacity [L][13] (float64 inputs); features [L][F];
        // with derivatives the rows of M, gro and dc/do (per colour) as 4-lane (x, y, z, 0) vectors
        std::vector<S> cz, geo, fp;
        struct DerivIn { V4 Mr[3], o, dc[3]; };
        std::vector<DerivIn> dpk;
        const bool need_geo = !FROM_SCREEN;
        StagedPairs<S> *mine = save_pairs ? &(*stage)[omp_get_thread_num()] : nullptr;
        std::vector<int32_t> *pairs = save_pairs ? &mine->pos : nullptr;
        std::vector<S> *pair_ex = save_pairs ? &mine->ex : nullptr;
#pragma omp for schedule(dynamic, 1)
        for (int64_t t = 0; t < n_tiles; ++t) {
            const int64_t ty = t / tiles_x, tx = t % tiles_x;
            const int64_t *ids = fid + toff[t], L = toff[t + 1] - toff[t];
            if (save_pairs) { stage_of[t] = omp_get_thread_num(); stage_at[t] = (int64_t)pairs->size(); }
            const int64_t i1 = std::min<int64_t>(H, (ty + 1) * TILE), j1 = std::min<int64_t>(W, (tx + 1) * TILE);
            tile.load(scr, ids, L);
            cz.resize(L * 4);
            if (need_geo) geo.resize(L * 13);
            if (derivatives) dpk.resize(L);
            if (F) fp.resize(L * F);
            for (int64_t k = 0; k < L; ++k) {
                const int64_t r = ids[k];
                if (k + 8 < L) {  // a gather from all over the row arrays: fetch ahead
                    const int64_t rn = ids[k + 8];
                    __builtin_prefetch(pcol + rn * 3);
                    __builtin_prefetch(pz + rn);
                    if (need_geo || derivatives) { __builtin_prefetch(pM + rn * 9); __builtin_prefetch(pgro + rn * 3); }
                    if (need_geo) __builtin_prefetch(pop + rn);
                    if (derivatives) __builtin_prefetch(pdc + rn * 9);
                    if (F) __builtin_prefetch(pf + rn * F);
                }
                S *q = &cz[k * 4];
                q[0] = pcol[r * 3]; q[1] = pcol[r * 3 + 1]; q[2] = pcol[r * 3 + 2]; q[3] = pz[r];
                if (need_geo) {
                    S *g = &geo[k * 13];
                    for (int e = 0; e < 9; ++e) g[e] = pM[r * 9 + e];
                    for (int e = 0; e < 3; ++e) g[9 + e] = pgro[r * 3 + e];
                    g[12] = pop[r];
                }
                if (derivatives) {
                    DerivIn &P = dpk[k];
                    const S *Mr = pM + r * 9, *o = pgro + r * 3, *dc = pdc + r * 9;
                    for (int j = 0; j < 3; ++j) {
                        P.Mr[j] = V4{Mr[j * 3], Mr[j * 3 + 1], Mr[j * 3 + 2], S(0)};
                        P.dc[j] = V4{dc[j * 3], dc[j * 3 + 1], dc[j * 3 + 2], S(0)};
                    }
                    P.o = V4{o[0], o[1], o[2], S(0)};
                }
                for (int64_t e = 0; e < F; ++e) fp[k * F + e] = pf[r * F + e];
            }
            if (prange) {
                // one sub-list per BLOCK x BLOCK block (index by * NBLK + bx) of the list entries whose pixel range
                // meets the block, in list order
                const int32_t ti0 = (int32_t)(ty * TILE), tj0 = (int32_t)(tx * TILE);
                for (int b = 0; b < NBLK * NBLK; ++b) subs[b].clear();
                for (int64_t k = 0; k < L; ++k) {
                    const int32_t *rg = &tile.rg[k * 4];
                    const int bx0 = std::max(0, (rg[0] - tj0) / BLOCK), bx1 = std::min(NBLK - 1, (rg[1] - tj0) >= 0 ? (rg[1] - tj0) / BLOCK : -1);
                    const int by0 = std::max(0, (rg[2] - ti0) / BLOCK), by1 = std::min(NBLK - 1, (rg[3] - ti0) >= 0 ? (rg[3] - ti0) / BLOCK : -1);
                    for (int by = by0; by <= by1; ++by)
                        for (int bx = bx0; bx <= bx1; ++bx) subs[by * NBLK + bx].push_back((int32_t)k);
                }
                for (int b = 0; b < NBLK * NBLK; ++b) packs[b].load(tile, subs[b].data(), (int64_t)subs[b].size());
            }
            for (int64_t i = ty * TILE; i < i1; ++i) {
                for (int64_t j = tx * TILE; j < j1; ++j) {
                    const int64_t pix = i * W + j;
                    const TilePack &tp = prange ? packs[((i - ty * TILE) / BLOCK) * NBLK + (j - tx * TILE) / BLOCK] : tile;
                    const S d[3] = {pdir[pix * 3], pdir[pix * 3 + 1], pdir[pix * 3 + 2]};
                    const double d64[3] = {(double)d[0], (double)d[1], (double)d[2]};
                    V4 u4 = {0, 0, 0, 0}, v4 = {0, 0, 0, 0};
                    if (derivatives)
                        for (int k = 0; k < 3; ++k) { u4[k] = pbasis[pix * 6 + k]; v4[k] = pbasis[pix * 6 + 3 + k]; }
                    double Tb = 1.0;  // float64 inputs: running product of (1 - alpha) of the re-evaluated alphas
                    // exclusive sum of alpha beta_* / (1 - alpha): in float64 (the reference's cumsum; components
                    // 0..3 in a vector, 4 beside it), and in the input dtype (index_add)
                    D4 Sx4 = {0, 0, 0, 0};
                    double Sx_4 = 0;
                    V4 Sf4v = {0, 0, 0, 0};
                    S Sf_4 = 0;
                    S c_rgb[3] = {0, 0, 0}, c_depth = 0, c_depthz = 0, wmax = 0;
                    V4 cdl[3] = {{0, 0, 0, 0}, {0, 0, 0, 0}, {0, 0, 0, 0}};  // dL of colour c, components 0..3
                    S cdl4[3] = {0, 0, 0};                                  // and component 4
                    for (int64_t k = 0; k < F; ++k) facc[k] = 0;
                    int64_t best = -1, cnt = 0;
                    Pair<S> p;
                    const double Ts = screen_ray(tp, tile, d64, [&](const Hit &h) __attribute__((always_inline)) {
                        const int32_t r = h.row;
                        const int64_t kp = h.pos;  // the pair's position in the tile list: its packed inputs
                        const S *Mr = need_geo ? &geo[kp * 13] : nullptr, *o = need_geo ? Mr + 9 : nullptr;
                        // alpha, tau = -(gro . g) / |g|^2, and (derivatives) grd = g / |g| and gro . grd
                        S a, araw, ex, tau, inv_gn = 0, e[3] = {0, 0, 0}, proj = 0;
                        double Tpair;
                        if constexpr (FROM_SCREEN) {
                            a = (S)h.alpha;
                            araw = (S)h.araw;
                            ex = (S)h.ex;
                            tau = (S)(-h.num / h.den);
                            Tpair = h.T;
                            if (derivatives) {  // grd and gro . grd in float64, rounded once
                                const double ig = 1.0 / std::sqrt(h.den);
                                inv_gn = (S)ig;
                                proj = (S)(h.num * ig);
                                const V4 *Mv = dpk[kp].Mr;
                                for (int j = 0; j < 3; ++j)
                                    e[j] = (S)(((double)Mv[j][0] * d64[0] + (double)Mv[j][1] * d64[1] + (double)Mv[j][2] * d64[2]) * ig);
                            }
                        } else {
                            p.eval(Mr, o, Mr[12], d);
                            a = p.a;
                            araw = p.araw;
                            ex = p.ex;
                            tau = p.tau();
                            inv_gn = p.inv_gn;
                            for (int j = 0; j < 3; ++j) e[j] = p.e[j];
                            proj = o[0] * e[0] + o[1] * e[1] + o[2] * e[2];
                            Tpair = Tb;
                            Tb *= 1.0 - (double)a;
                        }
                        const S T = (S)Tpair;
                        const S w = a * T;
                        ++cnt;
                        const S *col = &cz[kp * 4];
                        for (int c = 0; c < 3; ++c) c_rgb[c] += w * col[c];
                        c_depth += w * tau;
                        c_depthz += w * col[3];
                        if (w > wmax) { wmax = w; best = r; }
                        const S *fr = F ? &fp[kp * F] : nullptr;
                        for (int64_t k = 0; k < F; ++k) facc[k] += w * fr[k];
                        if (derivatives) {  // on (x, y, z, 0) vectors, the same operations per lane as the scalar form
                            const DerivIn &P = dpk[kp];
                            const V4 e4 = {e[0], e[1], e[2], S(0)};
                            const V4 pp = P.o - proj * e4;
                            const V4 q = P.Mr[0] * pp[0] + P.Mr[1] * pp[1] + P.Mr[2] * pp[2];  // M^T perp
                            const S sd = proj * inv_gn;
                            const S unc = araw < (S)ALPHA_MAX ? S(1) : S(0);
                            const V4 qu = q * u4, qv = q * v4;
                            // B[0..3] in a vector, B[4] beside it
                            const V4 Bv = {-q[0] * unc, -q[1] * unc, -q[2] * unc, sd * (qu[0] + qu[1] + qu[2]) * unc};
                            const S B4 = sd * (qv[0] + qv[1] + qv[2]) * unc;
                            const V4 Sxf = __builtin_convertvector(Sx4, V4);
                            const S Sxf4 = (S)Sx_4;
                            for (int c = 0; c < 3; ++c) {
                                // lane 3 adds dc's zero lane: the same value as the scalar form without the add
                                const V4 geo = (Bv - Sxf) * col[c] + P.dc[c];
                                cdl[c] += w * geo;
                                cdl4[c] += w * ((B4 - Sxf4) * col[c]);
                            }
                            const S a_1a = a / (S(1) - a);
                            const V4 ratio = a_1a * Bv;
                            const S ratio4 = a_1a * B4;
                            Sx4 += __builtin_convertvector(ratio, D4);
                            Sx_4 += (double)ratio4;
                            Sf4v += ratio;
                            Sf_4 += ratio4;
                        }
                        if (pairs) { pairs->push_back(h.pos); pair_ex->push_back(ex); }
                    });
                    const S T = (S)(FROM_SCREEN ? Ts : Tb);
                    for (int c = 0; c < 3; ++c) orgb[pix * 3 + c] = c_rgb[c] + T * bgc[c];
                    oa[pix] = S(1) - T;
                    od[pix] = c_depth;
                    odz[pix] = c_depthz;
                    odr[pix] = best;
                    odw[pix] = wmax;
                    ocount[pix] = cnt;
                    for (int64_t k = 0; k < F; ++k) of[pix * F + k] = facc[k];
                    if (derivatives)
                        for (int c = 0; c < 3; ++c) {
                            for (int k = 0; k < 4; ++k) odL[pix * 15 + c * 5 + k] = cdl[c][k] - bgc[c] * (T * Sf4v[k]);
                            odL[pix * 15 + c * 5 + 4] = cdl4[c] - bgc[c] * (T * Sf_4);
                        }
                }
            }
        }
    }

    torch::Tensor pair_pos = torch::zeros({0}, fopt.dtype(at::kInt));
    torch::Tensor pix_offsets = torch::zeros({0}, fopt.dtype(at::kLong));
    torch::Tensor pair_ex = torch::zeros({0}, fopt);
    if (save_pairs) {
        pix_offsets = torch::zeros({H * W + 1}, fopt.dtype(at::kLong));
        int64_t *po = pix_offsets.data_ptr<int64_t>();
        for (int64_t p = 0; p < H * W; ++p) po[p + 1] = po[p] + ocount[p];
        pair_pos = torch::empty({po[H * W]}, fopt.dtype(at::kInt));
        int32_t *pr = pair_pos.data_ptr<int32_t>();
        pair_ex = torch::empty({po[H * W]}, fopt);
        S *pe = pair_ex.data_ptr<S>();
#pragma omp parallel for schedule(dynamic, 4) num_threads(nt)
        for (int64_t t = 0; t < n_tiles; ++t) {
            const int64_t ty = t / tiles_x, tx = t % tiles_x;
            const int32_t *src = (*stage)[stage_of[t]].pos.data() + stage_at[t];
            const S *src_ex = (*stage)[stage_of[t]].ex.data() + stage_at[t];
            const int64_t i1 = std::min<int64_t>(H, (ty + 1) * TILE), j1 = std::min<int64_t>(W, (tx + 1) * TILE);
            for (int64_t i = ty * TILE; i < i1; ++i)
                for (int64_t j = tx * TILE; j < j1; ++j) {
                    const int64_t pix = i * W + j;
                    std::copy(src, src + ocount[pix], pr + po[pix]);
                    std::copy(src_ex, src_ex + ocount[pix], pe + po[pix]);
                    src += ocount[pix];
                    src_ex += ocount[pix];
                }
        }
    }
    return {rgb, alpha, depth, depthz, dom_row, dom_w, feat_out, dL, count, pair_pos, pix_offsets, pair_ex};
}

std::vector<torch::Tensor> render_fwd(torch::Tensor tile_offsets, torch::Tensor flatten_ids, int64_t tiles_x,
                                      int64_t tiles_y, int64_t W, int64_t H, torch::Tensor M, torch::Tensor gro,
                                      torch::Tensor opacity, torch::Tensor colors, torch::Tensor dc_do,
                                      torch::Tensor zc, torch::Tensor feats, torch::Tensor dirs, torch::Tensor basis,
                                      torch::Tensor bg, torch::Tensor ranges, bool derivatives, bool save_pairs) {
    TORCH_CHECK(ranges.numel() == 0 || (ranges.scalar_type() == at::kInt && ranges.is_contiguous() &&
                                        ranges.dim() == 2 && ranges.size(0) == M.size(0) && ranges.size(1) == 4),
                "ranges must be empty or [n,4] int32 (j0, j1, i0, i1)");
    TORCH_CHECK(tile_offsets.scalar_type() == at::kLong && flatten_ids.scalar_type() == at::kLong,
                "tile_offsets and flatten_ids must be int64");
    TORCH_CHECK(tile_offsets.numel() == tiles_x * tiles_y + 1, "tile_offsets must have tiles_x * tiles_y + 1 entries");
    const auto dt = M.scalar_type();
    for (const auto *t : {&M, &gro, &opacity, &colors, &zc, &dirs, &bg})
        TORCH_CHECK(t->device().is_cpu() && t->scalar_type() == dt && t->is_contiguous(),
                    "all float inputs must be contiguous CPU tensors of one dtype");
    if (derivatives)
        TORCH_CHECK(dc_do.scalar_type() == dt && basis.scalar_type() == dt && dc_do.is_contiguous() && basis.is_contiguous(),
                    "dc_do and basis must match M");
    if (feats.dim() == 2) TORCH_CHECK(feats.scalar_type() == dt && feats.is_contiguous() && feats.size(0) == M.size(0), "feats must be [n,F] of the dtype of M");
    std::vector<torch::Tensor> out;
    AT_DISPATCH_FLOATING_TYPES(dt, "render_fwd_cpu", [&] {
        if (derivatives)
            out = render_fwd_impl<scalar_t, true>(tile_offsets, flatten_ids, tiles_x, tiles_y, W, H, M, gro, opacity,
                                                  colors, dc_do, zc, feats, dirs, basis, bg, ranges, save_pairs);
        else
            out = render_fwd_impl<scalar_t, false>(tile_offsets, flatten_ids, tiles_x, tiles_y, W, H, M, gro, opacity,
                                                   colors, dc_do, zc, feats, dirs, basis, bg, ranges, save_pairs);
    });
    return out;
}

}  // namespace plenoci_cpu
