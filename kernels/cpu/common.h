// Shared parts of the CPU 3DGUT rasteriser (plenoci_ns/render/cpu.py): the float64 contributor screening and the
// per-pair blend terms, written to reproduce plenoci_ns/render/reference.py pair for pair. Transmittances are running
// float64 products of (1 - alpha) where the reference exponentiates a float64 cumulative sum of log(1 - alpha): the
// same value to ~1e-15 relative (float64) / ~1e-7 (float32 inputs), two transcendentals fewer per pair.
//
// Screening (reference.py `_Screen` / `_screen_tile`, float64, decides WHICH pairs contribute):
//   A = M^T M, b = M^T gro, c = |gro|^2 per Gaussian; per ray d: d_perp^2 = c - (b.d)^2 / (d^T A d)
//   (eq. 3 and 9: squared distance of the ray to the Gaussian centre in its canonical frame), alpha =
//   min(0.999, opacity exp(-d_perp^2 / 2)); a pair is kept when alpha >= 1/255 and the running transmittance after
//   it stays above 1e-4 (gsplat's early stop: the pair that would reach it and every later one are dropped).
// Blend (reference.py `_blend_tile`, input dtype): g = M d, grd = g / |g|, beta = -|grd x gro|^2 / 2,
//   alpha = min(0.999, opacity exp(beta)), T_i = exp(sum_{j<i} log(1 - alpha_j)), w_i = alpha_i T_i
//   (render_fwd.cpp takes alpha, T, |g| and gro . g of float32 inputs from the float64 screening, `Hit`).

#pragma once

#include <torch/extension.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <vector>

namespace plenoci_cpu {

constexpr int TILE = 16;
constexpr int BLOCK = 4;             // render_fwd.cpp screens per BLOCK x BLOCK pixel block of a tile
constexpr int NBLK = TILE / BLOCK;
constexpr double ALPHA_THRESHOLD = 1.0 / 255.0;
constexpr double ALPHA_MAX = 0.999;
constexpr double T_MIN = 1e-4;

// float64 per-Gaussian screening terms (reference.py `_Screen`), one row of STRIDE doubles per prepared Gaussian
// (A00, A11, A22, 2A01, 2A02, 2A12, b0, b1, b2, c, k2, opacity, then the row's pixel range j0, j1, i0, i1 as four
// int32 in the last two): one row is gathered once per tile list it is in, its range with it.
struct Screen {
    static constexpr int STRIDE = 14;
    std::vector<double> rows;  // [n, STRIDE]

    // ranges: [n,4] int32 pixel ranges (intersect.ellipsoid_pixel_ranges) or null
    template <typename scalar_t>
    Screen(const scalar_t *M, const scalar_t *gro, const scalar_t *opacity, const int32_t *ranges, int64_t n)
        : rows(n * STRIDE) {
        at::parallel_for(0, n, 1024, [&](int64_t r0, int64_t r1) {
            for (int64_t r = r0; r < r1; ++r) {
                double m[9], o[3];
                for (int k = 0; k < 9; ++k) m[k] = (double)M[r * 9 + k];
                for (int k = 0; k < 3; ++k) o[k] = (double)gro[r * 3 + k];
                double A[3][3];
                for (int i = 0; i < 3; ++i)
                    for (int j = 0; j < 3; ++j) A[i][j] = m[0 * 3 + i] * m[0 * 3 + j] + m[1 * 3 + i] * m[1 * 3 + j] + m[2 * 3 + i] * m[2 * 3 + j];
                double *w = &rows[r * STRIDE];
                w[0] = A[0][0]; w[1] = A[1][1]; w[2] = A[2][2];
                w[3] = 2 * A[0][1]; w[4] = 2 * A[0][2]; w[5] = 2 * A[1][2];
                for (int i = 0; i < 3; ++i) w[6 + i] = m[0 * 3 + i] * o[0] + m[1 * 3 + i] * o[1] + m[2 * 3 + i] * o[2];
                w[9] = o[0] * o[0] + o[1] * o[1] + o[2] * o[2];
                const double op = (double)opacity[r];
                // alpha >= 1/255 <=> d_perp^2 <= 2 ln(255 opacity); the margin keeps borderline pairs for the exact test
                w[10] = 2 * std::log(op * 255.0) * (1 + 1e-6) + 1e-9;
                w[11] = op;
                if (ranges) std::memcpy(&w[12], ranges + r * 4, 4 * sizeof(int32_t));
            }
        });
    }
};

// One tile's list (or a block's sub-list of it) packed as structure-of-arrays, so that the screening loop runs over
// contiguous memory. pos[k]: the entry's position in the tile's list (what the forward saves for the backward, and
// where a sub-list's entry is in the whole-tile pack). A block's sub-list holds only what the dense screening reads
// (A, b, ck = c - k2) and pos; the survivors read c, k2, opacity and the row from the whole-tile pack.
struct TilePack {
    std::vector<double> a0, a1, a2, a3, a4, a5, b0, b1, b2, ck, c, k2, op;
    std::vector<int32_t> row, pos, rg;  // rg: [L,4] pixel ranges (whole-tile packs only)
    int64_t L = 0;

    void resize(int64_t n, bool whole) {
        L = n;
        for (auto *v : {&a0, &a1, &a2, &a3, &a4, &a5, &b0, &b1, &b2, &ck}) v->resize(n);
        pos.resize(n);
        if (whole) {
            for (auto *v : {&c, &k2, &op}) v->resize(n);
            row.resize(n);
        }
    }

    // the whole tile list `ids` (n entries, in order): one gather of each row from the screening table
    void load(const Screen &s, const int64_t *ids, int64_t n) {
        resize(n, true);
        rg.resize(n * 4);
        for (int64_t k = 0; k < n; ++k) {
            const int64_t r = ids[k];
            const double *w = &s.rows[r * Screen::STRIDE];
            row[k] = (int32_t)r;
            pos[k] = (int32_t)k;
            a0[k] = w[0]; a1[k] = w[1]; a2[k] = w[2]; a3[k] = w[3]; a4[k] = w[4]; a5[k] = w[5];
            b0[k] = w[6]; b1[k] = w[7]; b2[k] = w[8]; c[k] = w[9]; k2[k] = w[10]; op[k] = w[11];
            ck[k] = w[9] - w[10];
            std::memcpy(&rg[k * 4], &w[12], 4 * sizeof(int32_t));
        }
    }

    // entries sel[0..n) of a loaded tile pack (a block's sub-list), order kept; copied from cache-resident memory
    void load(const TilePack &t, const int32_t *sel, int64_t n) {
        resize(n, false);
        for (int64_t k = 0; k < n; ++k) {
            const int32_t q = sel[k];
            pos[k] = t.pos[q];
            a0[k] = t.a0[q]; a1[k] = t.a1[q]; a2[k] = t.a2[q]; a3[k] = t.a3[q]; a4[k] = t.a4[q]; a5[k] = t.a5[q];
            b0[k] = t.b0[q]; b1[k] = t.b1[q]; b2[k] = t.b2[q]; ck[k] = t.ck[q];
        }
    }
};

// One contributing pair as the screening found it (float64): T the transmittance before it, ex = exp(-d_perp^2 / 2),
// araw = opacity ex and alpha = min(0.999, araw) from d_perp^2 = c - num^2 / den, num = gro . g = b . d,
// den = |g|^2 = d^T A d (g = M d).
struct Hit {
    int32_t row, pos;
    double T, ex, alpha, araw, num, den;
};

// Calls on_pair(const Hit &) for every contributing pair of the ray d (front to back), as reference.py
// `_screen_tile`; returns the final transmittance. tp: the whole-tile pack or a block's sub-list of it, whole: the
// whole-tile pack.
template <typename OnPair>
__attribute__((always_inline)) inline double screen_ray(const TilePack &tp, const TilePack &whole, const double d[3],
                                                        OnPair &&on_pair) {
    constexpr int BLK = 64;
    const double dd0 = d[0] * d[0], dd1 = d[1] * d[1], dd2 = d[2] * d[2];
    const double dd3 = d[0] * d[1], dd4 = d[0] * d[2], dd5 = d[1] * d[2];
    double T = 1.0;  // transmittance over the kept pairs (float64; the reference sums log(1 - alpha) instead)
    double d2b[BLK], numb[BLK], denb[BLK];
    int surv[BLK];
    for (int64_t k0 = 0; k0 < tp.L; k0 += BLK) {
        const int nb = (int)std::min<int64_t>(BLK, tp.L - k0);
        // dense part (vectorised): d_perp^2 for a block of Gaussians
        for (int t = 0; t < nb; ++t) {
            const int64_t k = k0 + t;
            const double den = dd0 * tp.a0[k] + dd1 * tp.a1[k] + dd2 * tp.a2[k] + dd3 * tp.a3[k] + dd4 * tp.a4[k] +
                               dd5 * tp.a5[k];
            const double num = d[0] * tp.b0[k] + d[1] * tp.b1[k] + d[2] * tp.b2[k];
            numb[t] = num;
            denb[t] = den;
            // d_perp^2 <= k2 without the division (den = d^T A d > 0); k2's margin covers the rounding difference
            d2b[t] = tp.ck[k] * den - num * num;
        }
        int ns = 0;  // survivors of the pre-test, compacted without branches (order kept)
        for (int t = 0; t < nb; ++t) {
            surv[ns] = t;
            ns += d2b[t] <= 0;
        }
        for (int q = 0; q < ns; ++q) {
            const int t = surv[q];
            const int32_t w = tp.pos[k0 + t];
            const double d2x = whole.c[w] - numb[t] * numb[t] / denb[t];  // as reference.py: c - (b.d)^2 / (d^T A d)
            if (!(d2x <= whole.k2[w])) continue;
            const double d2 = d2x > 0 ? d2x : 0.0;
            const double ex = std::exp(-0.5 * d2), araw = whole.op[w] * ex;
            const double alpha = std::min(ALPHA_MAX, araw);
            if (alpha < ALPHA_THRESHOLD) continue;
            // early stop (reference: exp(cum + log1p(-alpha)) <= T_MIN): this pair and every later one are dropped
            const double Tn = T * (1.0 - alpha);
            if (Tn <= T_MIN) return T;
            on_pair(Hit{whole.row[w], w, T, ex, alpha, araw, numb[t], denb[t]});
            T = Tn;
        }
    }
    return T;
}

// Blend terms of one (ray, Gaussian) pair in the input dtype (reference.py `_blend_tile`).
template <typename scalar_t>
struct Pair {
    scalar_t g[3], gn, inv_gn, e[3], o[3], cr[3], d2, ex, araw, a;

    inline void eval(const scalar_t *M, const scalar_t *gro, scalar_t opacity, const scalar_t d[3]) {
        for (int j = 0; j < 3; ++j) g[j] = M[j * 3 + 0] * d[0] + M[j * 3 + 1] * d[1] + M[j * 3 + 2] * d[2];
        gn = std::sqrt(g[0] * g[0] + g[1] * g[1] + g[2] * g[2]);
        inv_gn = scalar_t(1) / gn;
        for (int j = 0; j < 3; ++j) { e[j] = g[j] * inv_gn; o[j] = gro[j]; }
        cr[0] = e[1] * o[2] - e[2] * o[1];
        cr[1] = e[2] * o[0] - e[0] * o[2];
        cr[2] = e[0] * o[1] - e[1] * o[0];
        d2 = cr[0] * cr[0] + cr[1] * cr[1] + cr[2] * cr[2];
        ex = std::exp(scalar_t(-0.5) * d2);
        araw = opacity * ex;
        a = std::min(araw, scalar_t(ALPHA_MAX));
    }

    // distance along the ray to the max-response point (eq. 4, |d| = 1)
    inline scalar_t tau() const { return -(o[0] * g[0] + o[1] * g[1] + o[2] * g[2]) * (inv_gn * inv_gn); }
};

// 4 lanes of the input dtype (GCC / Clang vector extension: SSE or NEON registers, no ISA-specific code), and the
// float64 accumulation of such a vector into 4 consecutive doubles (each lane converted, then added, as the scalar
// `acc += (double)x`)
typedef float F4 __attribute__((vector_size(16)));
typedef double D4 __attribute__((vector_size(32)));
template <typename S> struct Vec4;
template <> struct Vec4<float> { using type = F4; };
template <> struct Vec4<double> { using type = D4; };

template <typename V>
__attribute__((always_inline)) inline void add_f64(double *p, V x) {
    D4 a;
    std::memcpy(&a, p, sizeof a);
    a += __builtin_convertvector(x, D4);
    std::memcpy(p, &a, sizeof a);
}

inline int threads() { return std::max(1, at::get_num_threads()); }

// Fetch row r of the per-row view arrays -- M [9], gro [3], opacity, colour [3], depth, or their gradients, which
// have the same layout -- ahead of a gather in random row order (the rasteriser's tile lists, the pre-pass's
// depth-row order).
template <typename S>
inline void prefetch_view_row(int64_t r, const S *M, const S *gro, const S *op, const S *col, const S *z) {
    __builtin_prefetch(M + r * 9);
    __builtin_prefetch(gro + r * 3);
    __builtin_prefetch(op + r);
    __builtin_prefetch(col + r * 3);
    __builtin_prefetch(z + r);
}

}  // namespace plenoci_cpu
