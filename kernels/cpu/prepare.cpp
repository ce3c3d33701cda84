// CPU per-view pre-pass (plenoci_ns/render/cpu.py `prepare_view_cpu`): for the kept, depth-sorted rows `ids` of a
// view, the quantities intersect.prepare_view computes with PyTorch ops, in one pass, and their backward:
//   q = quat / |quat|, R = R(q) (intersect.quat_to_rotmat), s = exp(log_scale) + eps,
//   M = S^-1 R^T (M[a][b] = R[b][a] / s[a]), RS = R S, gro = M (o - mu), opacity = sigmoid(logit),
//   z = (mu - o) . r_z (camera depth), colours c = max(SH(v) + 0.5, 0) with v = (mu - o) / |mu - o| (sh.sh_colors)
//   and, without gradient, their origin derivative dc/do = -(I - v v^T) G^T / |mu - o| (G = sum_k sh_k dB_k/dv).
// prepare_bwd maps the gradients of (M, gro, opacity, colours, z) to (means, quats, log scales, opacity logits,
// SH DC and rest coefficients) of the full Gaussian set (rows outside `ids` get zero). The PyTorch pre-pass stays
// the reference (tests/test_render_cpu.py compares both, forward and gradients).

#include "common.h"
#include "../sh_constants.h"

#include <type_traits>

namespace plenoci_cpu {

namespace sh {
using namespace plenoci_sh;  // C0 ... G3b: kernels/sh_constants.h

// basis values b[(deg+1)^2] at the unit direction (x, y, z): sh.sh_basis, gsplat's ordering and signs
template <typename S>
inline void basis(int deg, S x, S y, S z, S *b) {
    b[0] = (S)C0;
    if (deg >= 1) { b[1] = (S)(-C1) * y; b[2] = (S)C1 * z; b[3] = (S)(-C1) * x; }
    if (deg >= 2) {
        b[4] = (S)A2 * 2 * x * y; b[5] = (S)B2 * z * y; b[6] = (S)C2a * z * z - (S)C2b; b[7] = (S)B2 * z * x;
        b[8] = (S)A2 * (x * x - y * y);
    }
    if (deg >= 3) {
        const S fC1 = x * x - y * y, fS1 = 2 * x * y;
        const S fC2 = x * fC1 - y * fS1, fS2 = x * fS1 + y * fC1;
        const S F = (S)(-F3a) * z * z + (S)F3b;
        b[9] = (S)D3 * fS2; b[10] = (S)E3 * z * fS1; b[11] = F * y; b[12] = z * ((S)G3a * z * z - (S)G3b);
        b[13] = F * x; b[14] = (S)E3 * z * fC1; b[15] = (S)D3 * fC2;
    }
}

// gradients g[k][m] = d b_k / d v_m (v treated as free): sh.sh_basis_grad
template <typename S>
inline void basis_grad(int deg, S x, S y, S z, S (*g)[3]) {
    const int K = (deg + 1) * (deg + 1);
    for (int k = 0; k < K; ++k) g[k][0] = g[k][1] = g[k][2] = 0;
    if (deg >= 1) { g[1][1] = (S)(-C1); g[2][2] = (S)C1; g[3][0] = (S)(-C1); }
    if (deg >= 2) {
        g[4][0] = 2 * (S)A2 * y; g[4][1] = 2 * (S)A2 * x;
        g[5][1] = (S)B2 * z; g[5][2] = (S)B2 * y;
        g[6][2] = 2 * (S)C2a * z;
        g[7][0] = (S)B2 * z; g[7][2] = (S)B2 * x;
        g[8][0] = 2 * (S)A2 * x; g[8][1] = -2 * (S)A2 * y;
    }
    if (deg >= 3) {
        const S F = (S)(-F3a) * z * z + (S)F3b, dF = -2 * (S)F3a * z;
        g[9][0] = (S)D3 * 6 * x * y; g[9][1] = (S)D3 * 3 * (x * x - y * y);
        g[10][0] = (S)E3 * 2 * y * z; g[10][1] = (S)E3 * 2 * x * z; g[10][2] = (S)E3 * 2 * x * y;
        g[11][1] = F; g[11][2] = dF * y;
        g[12][2] = 3 * (S)G3a * z * z - (S)G3b;
        g[13][0] = F; g[13][2] = dF * x;
        g[14][0] = (S)E3 * 2 * x * z; g[14][1] = -(S)E3 * 2 * y * z; g[14][2] = (S)E3 * (x * x - y * y);
        g[15][0] = (S)D3 * 3 * (x * x - y * y); g[15][1] = -(S)D3 * 6 * x * y;
    }
}
}  // namespace sh

// f(std::integral_constant<int, D>{}) for the SH degree deg = D in 0..3: the per-row loops over the (D + 1)^2
// coefficients unroll and the basis gradients of unused degrees fold away
template <typename Fn>
inline void with_degree(int64_t deg, Fn &&f) {
    switch (deg) {
        case 0: f(std::integral_constant<int, 0>{}); break;
        case 1: f(std::integral_constant<int, 1>{}); break;
        case 2: f(std::integral_constant<int, 2>{}); break;
        default: f(std::integral_constant<int, 3>{}); break;
    }
}

// The rows r of `ids` [n] (unique ids into N Gaussians) in the order of increasing id: the passes below visit the
// rows in this order, so that the per-Gaussian inputs (and prepare_bwd's outputs) are read and written sequentially
// instead of in depth order (a random gather over N rows: twice the time at N = 20k).
inline std::vector<int32_t> rows_by_id(const int64_t *ids, int64_t n, int64_t N) {
    std::vector<int32_t> at_id(N, -1), order;
    order.reserve(n);
    for (int64_t r = 0; r < n; ++r) at_id[ids[r]] = (int32_t)r;
    for (int64_t i = 0; i < N; ++i)
        if (at_id[i] >= 0) order.push_back(at_id[i]);
    return order;
}

// One row's geometry: normalised quaternion, rotation, scales, M.
template <typename S>
struct Geo {
    S qn[4], qnorm, R[3][3], s[3], M[3][3];

    inline void eval(const S *quat, const S *log_scale, S eps) {
        qnorm = std::sqrt(quat[0] * quat[0] + quat[1] * quat[1] + quat[2] * quat[2] + quat[3] * quat[3]);
        for (int k = 0; k < 4; ++k) qn[k] = quat[k] / qnorm;
        const S w = qn[0], x = qn[1], y = qn[2], z = qn[3];
        R[0][0] = 1 - 2 * (y * y + z * z); R[0][1] = 2 * (x * y - w * z); R[0][2] = 2 * (x * z + w * y);
        R[1][0] = 2 * (x * y + w * z); R[1][1] = 1 - 2 * (x * x + z * z); R[1][2] = 2 * (y * z - w * x);
        R[2][0] = 2 * (x * z - w * y); R[2][1] = 2 * (y * z + w * x); R[2][2] = 1 - 2 * (x * x + y * y);
        for (int a = 0; a < 3; ++a) s[a] = std::exp(log_scale[a]) + eps;
        for (int a = 0; a < 3; ++a)
            for (int b = 0; b < 3; ++b) M[a][b] = R[b][a] / s[a];
    }
};

template <typename S>
std::vector<torch::Tensor> prepare_fwd_impl(const torch::Tensor &means, const torch::Tensor &quats,
                                            const torch::Tensor &log_scales, const torch::Tensor &logits,
                                            const torch::Tensor &f_dc, const torch::Tensor &f_rest,
                                            const torch::Tensor &ids, const torch::Tensor &origin,
                                            const torch::Tensor &rz, int64_t deg, double eps, bool with_dc) {
    const int64_t n = ids.numel(), Kr = f_rest.size(1), K = (deg + 1) * (deg + 1);
    auto opt = means.options();
    auto M = torch::empty({n, 9}, opt), RS = torch::empty({n, 9}, opt), gro = torch::empty({n, 3}, opt);
    auto op = torch::empty({n}, opt), col = torch::empty({n, 3}, opt), z = torch::empty({n}, opt);
    auto mu_k = torch::empty({n, 3}, opt), dc = torch::zeros({with_dc ? n : 0, 9}, opt);
    const S *pm = means.data_ptr<S>(), *pq = quats.data_ptr<S>(), *ps = log_scales.data_ptr<S>();
    const S *pl = logits.data_ptr<S>(), *pdc = f_dc.data_ptr<S>(), *prest = Kr ? f_rest.data_ptr<S>() : nullptr;
    const int64_t *pid = ids.data_ptr<int64_t>();
    const S o[3] = {origin.data_ptr<S>()[0], origin.data_ptr<S>()[1], origin.data_ptr<S>()[2]};
    const S r3[3] = {rz.data_ptr<S>()[0], rz.data_ptr<S>()[1], rz.data_ptr<S>()[2]};
    S *oM = M.data_ptr<S>(), *oRS = RS.data_ptr<S>(), *og = gro.data_ptr<S>(), *oop = op.data_ptr<S>();
    S *oc = col.data_ptr<S>(), *oz = z.data_ptr<S>(), *omu = mu_k.data_ptr<S>(), *odc = with_dc ? dc.data_ptr<S>() : nullptr;
    const std::vector<int32_t> order = rows_by_id(pid, n, means.size(0));
    with_degree(deg, [&](auto D) {
    constexpr int DEG = decltype(D)::value, K = (DEG + 1) * (DEG + 1);
    at::parallel_for(0, n, 256, [&](int64_t t0, int64_t t1) {
        S b[K], gb[K][3];
        for (int64_t t = t0; t < t1; ++t) {
            const int64_t r = order[t], i = pid[r];
            if (t + 8 < t1) {  // the outputs are written in depth-row order: a random scatter
                const int64_t rp = order[t + 8];
                __builtin_prefetch(oM + rp * 9, 1);
                __builtin_prefetch(oRS + rp * 9, 1);
                __builtin_prefetch(og + rp * 3, 1);
                __builtin_prefetch(oz + rp, 1);
                __builtin_prefetch(oop + rp, 1);
                __builtin_prefetch(oc + rp * 3, 1);
                __builtin_prefetch(omu + rp * 3, 1);
                if (with_dc) __builtin_prefetch(odc + rp * 9, 1);
            }
            Geo<S> G;
            G.eval(pq + i * 4, ps + i * 3, (S)eps);
            const S *mu = pm + i * 3;
            S dm[3];  // o - mu
            for (int a = 0; a < 3; ++a) { dm[a] = o[a] - mu[a]; omu[r * 3 + a] = mu[a]; }
            for (int a = 0; a < 3; ++a) {
                for (int c = 0; c < 3; ++c) { oM[r * 9 + a * 3 + c] = G.M[a][c]; oRS[r * 9 + a * 3 + c] = G.R[a][c] * G.s[c]; }
                og[r * 3 + a] = G.M[a][0] * dm[0] + G.M[a][1] * dm[1] + G.M[a][2] * dm[2];
            }
            oz[r] = -(dm[0] * r3[0] + dm[1] * r3[1] + dm[2] * r3[2]);
            oop[r] = S(1) / (S(1) + std::exp(-pl[i]));
            // colours from the camera centre (sh.sh_colors); the three channels' sums side by side, each in the
            // order of increasing coefficient
            const S d[3] = {-dm[0], -dm[1], -dm[2]};
            const S dist = std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
            const S v[3] = {d[0] / dist, d[1] / dist, d[2] / dist};
            sh::basis(DEG, v[0], v[1], v[2], b);
            const S *rest = prest ? prest + i * Kr * 3 : nullptr;  // rest[(k - 1) * 3 + c]
            S raw[3];
            for (int c = 0; c < 3; ++c) raw[c] = b[0] * pdc[i * 3 + c];
            for (int k = 1; k < K; ++k)
                for (int c = 0; c < 3; ++c) raw[c] += b[k] * rest[(k - 1) * 3 + c];
            for (int c = 0; c < 3; ++c) {
                raw[c] += S(0.5);
                oc[r * 3 + c] = raw[c] > 0 ? raw[c] : S(0);
            }
            if (with_dc) {
                sh::basis_grad(DEG, v[0], v[1], v[2], gb);
                S Gm[3][3] = {{0, 0, 0}, {0, 0, 0}, {0, 0, 0}};  // [channel][axis]
                for (int k = 1; k < K; ++k)
                    for (int c = 0; c < 3; ++c)
                        for (int m = 0; m < 3; ++m) Gm[c][m] += rest[(k - 1) * 3 + c] * gb[k][m];
                for (int c = 0; c < 3; ++c) {
                    const S gv = Gm[c][0] * v[0] + Gm[c][1] * v[1] + Gm[c][2] * v[2];
                    const S on = raw[c] > 0 ? S(1) : S(0);
                    for (int m = 0; m < 3; ++m) odc[r * 9 + c * 3 + m] = -(Gm[c][m] - gv * v[m]) / dist * on;
                }
            }
        }
    });
    });
    return {M, RS, gro, op, col, dc, z, mu_k};
}

template <typename S>
std::vector<torch::Tensor> prepare_bwd_impl(const torch::Tensor &means, const torch::Tensor &quats,
                                            const torch::Tensor &log_scales, const torch::Tensor &logits,
                                            const torch::Tensor &f_dc, const torch::Tensor &f_rest,
                                            const torch::Tensor &ids, const torch::Tensor &origin,
                                            const torch::Tensor &rz, int64_t deg, double eps,
                                            const torch::Tensor &gM, const torch::Tensor &ggro,
                                            const torch::Tensor &gop, const torch::Tensor &gcol,
                                            const torch::Tensor &gz) {
    const int64_t n = ids.numel(), N = means.size(0), Kr = f_rest.size(1), K = (deg + 1) * (deg + 1);
    auto opt = means.options();
    auto d_means = torch::zeros({N, 3}, opt), d_quats = torch::zeros({N, 4}, opt);
    auto d_scales = torch::zeros({N, 3}, opt), d_logits = torch::zeros_like(logits);
    auto d_dc = torch::zeros({N, 3}, opt), d_rest = torch::zeros_like(f_rest);
    const S *pm = means.data_ptr<S>(), *pq = quats.data_ptr<S>(), *ps = log_scales.data_ptr<S>();
    const S *pl = logits.data_ptr<S>(), *pdc = f_dc.data_ptr<S>(), *prest = Kr ? f_rest.data_ptr<S>() : nullptr;
    const int64_t *pid = ids.data_ptr<int64_t>();
    const S o[3] = {origin.data_ptr<S>()[0], origin.data_ptr<S>()[1], origin.data_ptr<S>()[2]};
    const S r3[3] = {rz.data_ptr<S>()[0], rz.data_ptr<S>()[1], rz.data_ptr<S>()[2]};
    const S *gMp = gM.data_ptr<S>(), *ggp = ggro.data_ptr<S>(), *gop_ = gop.data_ptr<S>(), *gcp = gcol.data_ptr<S>();
    const S *gzp = gz.data_ptr<S>();
    S *dmu = d_means.data_ptr<S>(), *dq = d_quats.data_ptr<S>(), *dsc = d_scales.data_ptr<S>();
    S *dlg = d_logits.data_ptr<S>(), *ddc = d_dc.data_ptr<S>(), *drest = Kr ? d_rest.data_ptr<S>() : nullptr;
    const std::vector<int32_t> order = rows_by_id(pid, n, means.size(0));
    with_degree(deg, [&](auto D) {
    constexpr int DEG = decltype(D)::value, K = (DEG + 1) * (DEG + 1);
    at::parallel_for(0, n, 256, [&](int64_t t0, int64_t t1) {
        S b[K], gb[K][3];
        for (int64_t t = t0; t < t1; ++t) {
            const int64_t r = order[t], i = pid[r];  // ids are unique: rows write disjoint entries
            if (t + 8 < t1)  // the upstream gradients are read in depth-row order: a random gather
                prefetch_view_row(order[t + 8], gMp, ggp, gop_, gcp, gzp);
            Geo<S> G;
            G.eval(pq + i * 4, ps + i * 3, (S)eps);
            const S *mu = pm + i * 3;
            const S dm[3] = {o[0] - mu[0], o[1] - mu[1], o[2] - mu[2]};
            const S *gg = ggp + r * 3;
            S dM[3][3], g_mu[3];
            for (int a = 0; a < 3; ++a)
                for (int c = 0; c < 3; ++c) dM[a][c] = gMp[r * 9 + a * 3 + c] + gg[a] * dm[c];
            for (int c = 0; c < 3; ++c)
                g_mu[c] = -(gg[0] * G.M[0][c] + gg[1] * G.M[1][c] + gg[2] * G.M[2][c]) + gzp[r] * r3[c];
            // M[a][c] = R[c][a] / s[a]
            S dR[3][3];
            for (int a = 0; a < 3; ++a) {
                S dsa = 0;
                for (int c = 0; c < 3; ++c) { dR[c][a] = dM[a][c] / G.s[a]; dsa -= dM[a][c] * G.M[a][c] / G.s[a]; }
                dsc[i * 3 + a] = dsa * (G.s[a] - (S)eps);  // s = exp(log_scale) + eps
            }
            const S w = G.qn[0], x = G.qn[1], y = G.qn[2], zq = G.qn[3];
            S dn[4];
            dn[0] = 2 * (-zq * dR[0][1] + y * dR[0][2] + zq * dR[1][0] - x * dR[1][2] - y * dR[2][0] + x * dR[2][1]);
            dn[1] = 2 * (y * dR[0][1] + zq * dR[0][2] + y * dR[1][0] - 2 * x * dR[1][1] - w * dR[1][2] + zq * dR[2][0] +
                         w * dR[2][1] - 2 * x * dR[2][2]);
            dn[2] = 2 * (-2 * y * dR[0][0] + x * dR[0][1] + w * dR[0][2] + x * dR[1][0] + zq * dR[1][2] - w * dR[2][0] +
                         zq * dR[2][1] - 2 * y * dR[2][2]);
            dn[3] = 2 * (-2 * zq * dR[0][0] - w * dR[0][1] + x * dR[0][2] + w * dR[1][0] - 2 * zq * dR[1][1] +
                         y * dR[1][2] + x * dR[2][0] + y * dR[2][1]);
            const S qd = G.qn[0] * dn[0] + G.qn[1] * dn[1] + G.qn[2] * dn[2] + G.qn[3] * dn[3];
            for (int k = 0; k < 4; ++k) dq[i * 4 + k] = (dn[k] - G.qn[k] * qd) / G.qnorm;
            const S sig = S(1) / (S(1) + std::exp(-pl[i]));
            dlg[i] = gop_[r] * sig * (S(1) - sig);
            // colours: c = max(raw, 0), raw = sum_k b_k(v) sh_k + 0.5 (torch's clamp_min passes where raw >= 0)
            const S d[3] = {-dm[0], -dm[1], -dm[2]};
            const S dist = std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
            const S v[3] = {d[0] / dist, d[1] / dist, d[2] / dist};
            sh::basis(DEG, v[0], v[1], v[2], b);
            if (DEG > 0) sh::basis_grad(DEG, v[0], v[1], v[2], gb);
            const S *rest = prest ? prest + i * Kr * 3 : nullptr;  // rest[(k - 1) * 3 + c], as its gradient
            S *drow = drest ? drest + i * Kr * 3 : nullptr;
            S raw[3], gc[3];
            for (int c = 0; c < 3; ++c) raw[c] = b[0] * pdc[i * 3 + c];
            for (int k = 1; k < K; ++k)
                for (int c = 0; c < 3; ++c) raw[c] += b[k] * rest[(k - 1) * 3 + c];
            for (int c = 0; c < 3; ++c) {
                raw[c] += S(0.5);
                gc[c] = raw[c] >= 0 ? gcp[r * 3 + c] : S(0);
                ddc[i * 3 + c] = gc[c] * b[0];
            }
            // dv = sum_c gc_c G_c with G_c[m] = sum_k sh_kc d b_k / d v_m (nine independent sums)
            S Gm[3][3] = {{0, 0, 0}, {0, 0, 0}, {0, 0, 0}};
            for (int k = 1; k < K; ++k)
                for (int c = 0; c < 3; ++c) {
                    drow[(k - 1) * 3 + c] = gc[c] * b[k];
                    for (int m = 0; m < 3; ++m) Gm[c][m] += rest[(k - 1) * 3 + c] * gb[k][m];
                }
            S dv[3];
            for (int m = 0; m < 3; ++m) dv[m] = gc[0] * Gm[0][m] + gc[1] * Gm[1][m] + gc[2] * Gm[2][m];
            const S vdv = v[0] * dv[0] + v[1] * dv[1] + v[2] * dv[2];
            for (int m = 0; m < 3; ++m) dmu[i * 3 + m] = g_mu[m] + (dv[m] - vdv * v[m]) / dist;
        }
    });
    });
    return {d_means, d_quats, d_scales, d_logits, d_dc, d_rest};
}

// The rows of a view (intersect.view_rows): ids i with z[i] >= near and opacity[i] >= 1/255 (both compared in the
// input dtype, as torch compares a tensor with a Python float), stably sorted by z (front to back, ties in id order).
// LSD radix sort on the depth's bits (order-preserving map of IEEE floats to unsigned integers, -0 as +0): the same
// order as torch.argsort(stable=True), in linear time.
template <typename S, typename U>
torch::Tensor view_rows_impl(const S *z, const S *op, int64_t N, S near) {
    std::vector<U> key;
    std::vector<int64_t> id;
    key.reserve(N);
    id.reserve(N);
    constexpr U sign = U(1) << (8 * sizeof(U) - 1);
    for (int64_t i = 0; i < N; ++i) {
        if (!(z[i] >= near && op[i] >= (S)ALPHA_THRESHOLD)) continue;
        const S zi = z[i] == 0 ? S(0) : z[i];
        U b;
        std::memcpy(&b, &zi, sizeof(U));
        key.push_back(b & sign ? ~b : b | sign);
        id.push_back(i);
    }
    const int64_t n = (int64_t)key.size();
    std::vector<U> key2(n);
    std::vector<int64_t> id2(n);
    constexpr int R = 11;
    constexpr U MASK = (U(1) << R) - 1;
    std::vector<int64_t> cnt((1 << R) + 1);
    for (int shift = 0; n > 0 && shift < (int)(8 * sizeof(U)); shift += R) {
        std::fill(cnt.begin(), cnt.end(), 0);
        for (int64_t k = 0; k < n; ++k) ++cnt[((key[k] >> shift) & MASK) + 1];
        if (cnt[((key[0] >> shift) & MASK) + 1] == n) continue;  // one bucket: order unchanged
        for (int b = 0; b < (1 << R); ++b) cnt[b + 1] += cnt[b];
        for (int64_t k = 0; k < n; ++k) {
            const int64_t dst = cnt[(key[k] >> shift) & MASK]++;
            key2[dst] = key[k];
            id2[dst] = id[k];
        }
        key.swap(key2);
        id.swap(id2);
    }
    auto out = torch::empty({n}, torch::kLong);
    std::copy(id.begin(), id.end(), out.data_ptr<int64_t>());
    return out;
}

torch::Tensor view_rows(torch::Tensor z, torch::Tensor opacity, double near) {
    TORCH_CHECK(z.dim() == 1 && opacity.numel() == z.numel() && z.is_contiguous() && opacity.is_contiguous() &&
                z.scalar_type() == opacity.scalar_type() && z.device().is_cpu(),
                "view_rows: z [N] and opacity [N], contiguous CPU tensors of one dtype");
    torch::Tensor out;
    if (z.scalar_type() == at::kFloat)
        out = view_rows_impl<float, uint32_t>(z.data_ptr<float>(), opacity.data_ptr<float>(), z.numel(), (float)near);
    else if (z.scalar_type() == at::kDouble)
        out = view_rows_impl<double, uint64_t>(z.data_ptr<double>(), opacity.data_ptr<double>(), z.numel(), near);
    else
        TORCH_CHECK(false, "view_rows: float32 or float64");
    return out;
}

static void check_inputs(const torch::Tensor &means, const torch::Tensor &quats, const torch::Tensor &log_scales,
                         const torch::Tensor &logits, const torch::Tensor &f_dc, const torch::Tensor &f_rest,
                         const torch::Tensor &ids, const torch::Tensor &origin, const torch::Tensor &rz, int64_t deg) {
    const auto dt = means.scalar_type();
    for (const auto *t : {&means, &quats, &log_scales, &logits, &f_dc, &f_rest, &origin, &rz})
        TORCH_CHECK(t->device().is_cpu() && t->scalar_type() == dt && t->is_contiguous(),
                    "prepare: all float inputs must be contiguous CPU tensors of one dtype");
    const int64_t N = means.size(0);
    TORCH_CHECK(means.dim() == 2 && means.size(1) == 3 && quats.size(0) == N && quats.size(1) == 4 &&
                log_scales.size(0) == N && log_scales.size(1) == 3 && logits.numel() == N && f_dc.size(0) == N &&
                f_dc.size(1) == 3 && f_rest.dim() == 3 && f_rest.size(0) == N && f_rest.size(2) == 3,
                "prepare: means [N,3], quats [N,4], scales [N,3], opacities [N], features_dc [N,3], features_rest [N,K,3]");
    TORCH_CHECK(deg >= 0 && deg <= 3 && (deg + 1) * (deg + 1) <= f_rest.size(1) + 1, "prepare: SH degree 0..3 within the coefficients");
    TORCH_CHECK(ids.scalar_type() == at::kLong && ids.is_contiguous(), "prepare: ids must be contiguous int64");
}

std::vector<torch::Tensor> prepare_fwd(torch::Tensor means, torch::Tensor quats, torch::Tensor log_scales,
                                       torch::Tensor logits, torch::Tensor f_dc, torch::Tensor f_rest,
                                       torch::Tensor ids, torch::Tensor origin, torch::Tensor rz, int64_t deg,
                                       double eps, bool with_dc) {
    check_inputs(means, quats, log_scales, logits, f_dc, f_rest, ids, origin, rz, deg);
    std::vector<torch::Tensor> out;
    AT_DISPATCH_FLOATING_TYPES(means.scalar_type(), "prepare_fwd_cpu", [&] {
        out = prepare_fwd_impl<scalar_t>(means, quats, log_scales, logits, f_dc, f_rest, ids, origin, rz, deg, eps, with_dc);
    });
    return out;
}

std::vector<torch::Tensor> prepare_bwd(torch::Tensor means, torch::Tensor quats, torch::Tensor log_scales,
                                       torch::Tensor logits, torch::Tensor f_dc, torch::Tensor f_rest,
                                       torch::Tensor ids, torch::Tensor origin, torch::Tensor rz, int64_t deg,
                                       double eps, torch::Tensor gM, torch::Tensor ggro, torch::Tensor gop,
                                       torch::Tensor gcol, torch::Tensor gz) {
    check_inputs(means, quats, log_scales, logits, f_dc, f_rest, ids, origin, rz, deg);
    const int64_t n = ids.numel();
    for (const auto *t : {&gM, &ggro, &gop, &gcol, &gz})
        TORCH_CHECK(t->scalar_type() == means.scalar_type() && t->is_contiguous() && t->size(0) == n,
                    "prepare_bwd: gradients must be contiguous, of the input dtype, one row per id");
    std::vector<torch::Tensor> out;
    AT_DISPATCH_FLOATING_TYPES(means.scalar_type(), "prepare_bwd_cpu", [&] {
        out = prepare_bwd_impl<scalar_t>(means, quats, log_scales, logits, f_dc, f_rest, ids, origin, rz, deg, eps,
                                         gM, ggro, gop, gcol, gz);
    });
    return out;
}

}  // namespace plenoci_cpu
