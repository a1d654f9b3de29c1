// Per-point kernels of the LiDAR-inertial odometry, compiled because numpy cannot fuse them.
//
// The library requires this module (luojia_map.native). Each kernel's caller, and its numpy
// reference: the oracle the tests compare it with by stated tolerances.
//
//   kernel           its caller (luojia_map.)             its reference (tests/reference/)
//   deskew           lio.scan.undistort                   scan.undistort
//   voxel_centroids  mapping.voxel_map.voxel_downsample   voxel_map.voxel_downsample
//   fit_planes       lio.matching.PointToPlane.search     matching.valid_planes
//   accumulate       lio.matching.PointToPlane            matching.accumulate
//   VoxelIndex       mapping.voxel_map.VoxelMap           voxel_map.VoxelTable
//   custom_points    io.codec.decode_custom               codec.custom_points
//   select_points    lio.scan.preprocess                  scan.select_points
//   propagate        lio.ieskf.propagate                  ieskf.propagate
//
// The arithmetic is plain IEEE double (float where the data are float32) in whatever order
// reads best, and the compiler may fuse multiply-adds where the target has them: nothing here
// has to repeat numpy's rounding. Every kernel releases the GIL: the occupancy grid runs on
// another thread meanwhile.

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <utility>
#include <vector>

#include "flat_map.hpp"

namespace py = pybind11;
using luojia::FlatMap;

namespace {

// C-contiguous arrays of T, converted on the way in when they are not.
template <class T>
using carray = py::array_t<T, py::array::c_style | py::array::forcecast>;
using Arr = carray<double>;

const double* data_of(const Arr& a, py::ssize_t rows, py::ssize_t cols, const char* name) {
    const py::ssize_t want = rows * cols;
    if (a.size() != want) {
        throw std::invalid_argument(std::string(name) + ": wrong size");
    }
    return a.data();
}

struct Vec3 {
    double x, y, z;
};

inline Vec3 cross(const Vec3& a, const Vec3& b) {
    return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
}

inline Vec3 matvec(const double* M, const Vec3& v) {
    return {M[0] * v.x + M[1] * v.y + M[2] * v.z, M[3] * v.x + M[4] * v.y + M[5] * v.z,
            M[6] * v.x + M[7] * v.y + M[8] * v.z};
}

// Exp(φ)·q by Rodrigues, q + a (φ×q) + b φ×(φ×q) with a = sinθ/θ, b = (1−cosθ)/θ²; series
// below θ = 1e-2 (truncation error ~θ⁶/5040, far under double rounding of the result).
inline Vec3 rotate_by_rotvec(const Vec3& phi, const Vec3& q) {
    const double t2 = phi.x * phi.x + phi.y * phi.y + phi.z * phi.z;
    double a, b;
    if (t2 < 1e-4) {
        a = 1.0 - t2 / 6.0 + t2 * t2 / 120.0;
        b = 0.5 - t2 / 24.0 + t2 * t2 / 720.0;
    } else {
        const double t = std::sqrt(t2);
        a = std::sin(t) / t;
        b = (1.0 - std::cos(t)) / t2;
    }
    const Vec3 c1 = cross(phi, q);
    const Vec3 c2 = cross(phi, c1);
    return {q.x + a * c1.x + b * c2.x, q.y + a * c1.y + b * c2.y, q.z + a * c1.z + b * c2.z};
}

// Backward propagation (FAST-LIO2, Xu et al. T-RO 2022 §IV-B.2). A point measured at t in
// IMU interval j (t_j ≤ t < t_{j+1}; before t_1 → 0, after the last start → the last) sees
// R(t) = R_j Exp(ω_j τ), p(t) = p_j + v_j τ + ½ a_j τ², τ = t − t_j, and becomes
// R_endᵀ (R(t) q + p(t) − p_end), q its position in the IMU frame.
py::array_t<double> deskew(const Arr& points, const Arr& times, const Arr& seg_t, const Arr& seg_R,
                           const Arr& seg_p, const Arr& seg_v, const Arr& seg_w, const Arr& seg_acc,
                           const Arr& R_end, const Arr& p_end) {
    const py::ssize_t n = times.size();
    const py::ssize_t m = seg_t.size();
    const double* P = data_of(points, n, 3, "points");
    const double* T = times.data();
    const double* st = seg_t.data();
    const double* sR = data_of(seg_R, m, 9, "seg_R");
    const double* sp = data_of(seg_p, m, 3, "seg_p");
    const double* sv = data_of(seg_v, m, 3, "seg_v");
    const double* sw = data_of(seg_w, m, 3, "seg_w");
    const double* sa = data_of(seg_acc, m, 3, "seg_acc");
    const double* Re = data_of(R_end, 3, 3, "R_end");
    const double* pe = data_of(p_end, 1, 3, "p_end");
    if (m == 0) throw std::invalid_argument("deskew needs at least one interval");
    py::array_t<double> out({n, py::ssize_t(3)});
    double* O = out.mutable_data();
    {
        py::gil_scoped_release nogil;
        // Per interval: A = R_endᵀR_j, b = R_endᵀ(p_j − p_end), c = R_endᵀv_j, d = R_endᵀa_j.
        std::vector<double> A(9 * m), b(3 * m), c(3 * m), d(3 * m);
        for (py::ssize_t j = 0; j < m; ++j) {
            for (int r = 0; r < 3; ++r) {
                for (int k = 0; k < 3; ++k) {
                    double s = 0.0;
                    for (int l = 0; l < 3; ++l) s += Re[3 * l + r] * sR[9 * j + 3 * l + k];
                    A[9 * j + 3 * r + k] = s;
                }
                double sb = 0.0, sc = 0.0, sd = 0.0;
                for (int l = 0; l < 3; ++l) {
                    sb += Re[3 * l + r] * (sp[3 * j + l] - pe[l]);
                    sc += Re[3 * l + r] * sv[3 * j + l];
                    sd += Re[3 * l + r] * sa[3 * j + l];
                }
                b[3 * j + r] = sb;
                c[3 * j + r] = sc;
                d[3 * j + r] = sd;
            }
        }
        for (py::ssize_t i = 0; i < n; ++i) {
            const double t = T[i];
            // j = how many interval starts after the first are ≤ t
            const py::ssize_t j = std::upper_bound(st + 1, st + m, t) - (st + 1);
            const double tau = t - st[j];
            const Vec3 q = {P[3 * i], P[3 * i + 1], P[3 * i + 2]};
            const Vec3 phi = {sw[3 * j] * tau, sw[3 * j + 1] * tau, sw[3 * j + 2] * tau};
            const Vec3 y = matvec(&A[9 * j], rotate_by_rotvec(phi, q));
            const double h = 0.5 * tau * tau;
            O[3 * i] = y.x + b[3 * j] + c[3 * j] * tau + d[3 * j] * h;
            O[3 * i + 1] = y.y + b[3 * j + 1] + c[3 * j + 1] * tau + d[3 * j + 1] * h;
            O[3 * i + 2] = y.z + b[3 * j + 2] + c[3 * j + 2] * tau + d[3 * j + 2] * h;
        }
    }
    return out;
}

// ---------------------------------------------------------------- IMU propagation

using M3 = std::array<double, 9>;

inline M3 mul3(const M3& A, const M3& B) {
    M3 C{};
    for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c)
            C[3 * r + c] = A[3 * r] * B[c] + A[3 * r + 1] * B[3 + c] + A[3 * r + 2] * B[6 + c];
    return C;
}

// I + a[φ]× + b[φ]×², the shape of both Exp (a = sinθ/θ, b = (1−cosθ)/θ²) and the right
// Jacobian (−(1−cosθ)/θ², (θ−sinθ)/θ³), with the series of geometry.so3_exp and
// geometry.so3_right_jacobian below θ = 1e-6.
inline M3 rodrigues(const double* phi, bool jacobian) {
    const double t2 = phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2];
    const double th = std::sqrt(t2);
    double a, b;
    if (th < 1e-6) {
        a = jacobian ? -(0.5 - t2 / 24.0) : 1.0 - t2 / 6.0;
        b = jacobian ? 1.0 / 6.0 - t2 / 120.0 : 0.5 - t2 / 24.0;
    } else {
        a = jacobian ? -(1.0 - std::cos(th)) / t2 : std::sin(th) / th;
        b = jacobian ? (th - std::sin(th)) / (t2 * th) : (1.0 - std::cos(th)) / t2;
    }
    const double x = phi[0], y = phi[1], z = phi[2];
    const M3 K = {0, -z, y, z, 0, -x, -y, x, 0};
    const M3 K2 = mul3(K, K);
    M3 out{};
    for (int i = 0; i < 9; ++i) out[i] = a * K[i] + b * K2[i] + (i % 4 == 0 ? 1.0 : 0.0);
    return out;
}

// Forward propagation over the knots t (m+1) from the state at t[0], interval by interval
// (FAST-LIO2 T-RO 2022 §IV-B, eqs. 2-8; right
// perturbation, error state [δθ δp δv δbg δba δg]). Interval j uses the mean of its end
// samples, the exact rotation for a constant rate, the specific force rotated at the
// mid-attitude; a gap interval holds the rate at zero world acceleration. P ← F P Fᵀ + Q_d.
py::tuple propagate(const Arr& R0, const Arr& p0, const Arr& v0, const Arr& bg, const Arr& ba,
                    const Arr& g, const Arr& P0, const Arr& t, const Arr& gyro, const Arr& accel,
                    const Arr& noise, const carray<bool>& gap) {
    constexpr int D = 18;
    const py::ssize_t m = t.size() - 1;
    if (m < 1) throw std::invalid_argument("propagate needs at least two knots");
    const double* T = t.data();
    const double* G = data_of(gyro, m + 1, 3, "gyro");
    const double* A = data_of(accel, m + 1, 3, "accel");
    const double* Pin = data_of(P0, D, D, "P");
    const double* nz = data_of(noise, 1, 6, "noise");  // + the gap rate and accel densities
    const bool* gp = gap.data();
    if (gap.size() != m) throw std::invalid_argument("gap: one flag per interval");
    M3 R;
    std::copy(data_of(R0, 3, 3, "R"), R0.data() + 9, R.begin());
    const double* bgv = data_of(bg, 1, 3, "bg");
    const double* bav = data_of(ba, 1, 3, "ba");
    const double* gv = data_of(g, 1, 3, "g");
    double pv[3], vv[3];
    std::copy(data_of(p0, 1, 3, "p"), p0.data() + 3, pv);
    std::copy(data_of(v0, 1, 3, "v"), v0.data() + 3, vv);
    py::array_t<double> Rs({m, py::ssize_t(3), py::ssize_t(3)}), ps({m, py::ssize_t(3)}),
        vs({m, py::ssize_t(3)}), ws({m, py::ssize_t(3)}), accs({m, py::ssize_t(3)});
    py::array_t<double> Pout({py::ssize_t(D), py::ssize_t(D)});
    double* oR = Rs.mutable_data();
    double* op = ps.mutable_data();
    double* ov = vs.mutable_data();
    double* ow = ws.mutable_data();
    double* oa = accs.mutable_data();
    double* PO = Pout.mutable_data();
    {
        py::gil_scoped_release nogil;
        std::vector<double> P(Pin, Pin + D * D), F(D * D), FP(D * D);
        for (py::ssize_t j = 0; j < m; ++j) {
            const double dt = T[j + 1] - T[j];
            double w[3], a[3], phi[3], hphi[3];
            for (int k = 0; k < 3; ++k) {
                w[k] = 0.5 * (G[3 * j + k] + G[3 * j + 3 + k]) - bgv[k];
                a[k] = 0.5 * (A[3 * j + k] + A[3 * j + 3 + k]) - bav[k];
                phi[k] = w[k] * dt;
                hphi[k] = 0.5 * phi[k];
            }
            const M3 E = rodrigues(phi, false), H = rodrigues(hphi, false);
            const M3 J = rodrigues(phi, true);
            const M3 Rm = mul3(R, H);
            if (gp[j])  // no IMU data: a specific force that cancels gravity
                for (int k = 0; k < 3; ++k)
                    a[k] = -(Rm[k] * gv[0] + Rm[3 + k] * gv[1] + Rm[6 + k] * gv[2]);
            double acc[3];
            for (int k = 0; k < 3; ++k)
                acc[k] =
                    gp[j] ? 0.0
                          : Rm[3 * k] * a[0] + Rm[3 * k + 1] * a[1] + Rm[3 * k + 2] * a[2] + gv[k];
            std::copy(R.begin(), R.end(), oR + 9 * j);
            for (int k = 0; k < 3; ++k) {
                op[3 * j + k] = pv[k];
                ov[3 * j + k] = vv[k];
                ow[3 * j + k] = w[k];
                oa[3 * j + k] = acc[k];
                pv[k] += vv[k] * dt + 0.5 * acc[k] * dt * dt;
                vv[k] += acc[k] * dt;
            }
            // F_x (T-RO 2022 eq. 7): dv/dθ = −R [H a]× dt, the force at the mid-attitude.
            const double ha[3] = {H[0] * a[0] + H[1] * a[1] + H[2] * a[2],
                                  H[3] * a[0] + H[4] * a[1] + H[5] * a[2],
                                  H[6] * a[0] + H[7] * a[1] + H[8] * a[2]};
            const M3 S = {0, -ha[2], ha[1], ha[2], 0, -ha[0], -ha[1], ha[0], 0};
            const M3 RS = mul3(R, S);
            std::fill(F.begin(), F.end(), 0.0);
            for (int i = 0; i < D; ++i) F[D * i + i] = 1.0;
            auto block = [&](int r0, int c0, int r, int c) -> double& {
                return F[D * (r0 + r) + c0 + c];
            };
            for (int r = 0; r < 3; ++r) {
                for (int c = 0; c < 3; ++c) {
                    const double dvdth = -RS[3 * r + c] * dt;
                    block(0, 0, r, c) = E[3 * c + r];  // Exp(φ)ᵀ
                    block(0, 9, r, c) = -J[3 * r + c] * dt;
                    block(3, 0, r, c) = 0.5 * dvdth * dt;
                    block(3, 12, r, c) = -0.5 * Rm[3 * r + c] * dt * dt;
                    block(6, 0, r, c) = dvdth;
                    block(6, 12, r, c) = -Rm[3 * r + c] * dt;
                }
                block(3, 6, r, r) = dt;
                block(3, 15, r, r) = 0.5 * dt * dt;
                block(6, 15, r, r) = dt;
            }
            for (int r = 0; r < D; ++r)  // FP = F P
                for (int c = 0; c < D; ++c) {
                    double s = 0.0;
                    for (int k = 0; k < D; ++k) s += F[D * r + k] * P[D * k + c];
                    FP[D * r + c] = s;
                }
            for (int r = 0; r < D; ++r)  // P = FP Fᵀ
                for (int c = 0; c < D; ++c) {
                    double s = 0.0;
                    for (int k = 0; k < D; ++k) s += FP[D * r + k] * F[D * c + k];
                    P[D * r + c] = s;
                }
            // where the IMU is silent the rate and velocity held are guesses: nz[4], nz[5]
            const double g_rate = gp[j] ? nz[4] : nz[0], g_acc = gp[j] ? nz[5] : nz[1];
            const double q[4] = {g_rate * g_rate * dt, g_acc * g_acc * dt, nz[2] * nz[2] * dt,
                                 nz[3] * nz[3] * dt};
            for (int k = 0; k < 3; ++k) {
                P[D * k + k] += q[0];              // gyro → δθ
                P[D * (6 + k) + 6 + k] += q[1];    // accel → δv
                P[D * (9 + k) + 9 + k] += q[2];    // gyro bias walk
                P[D * (12 + k) + 12 + k] += q[3];  // accel bias walk
            }
            R = mul3(R, E);
        }
        for (int r = 0; r < D; ++r)
            for (int c = 0; c < D; ++c) PO[D * r + c] = 0.5 * (P[D * r + c] + P[D * c + r]);
    }
    py::array_t<double> Rn({py::ssize_t(3), py::ssize_t(3)}), pn(3), vn(3);
    std::copy(R.begin(), R.end(), Rn.mutable_data());
    std::copy(pv, pv + 3, pn.mutable_data());
    std::copy(vv, vv + 3, vn.mutable_data());
    return py::make_tuple(Rn, pn, vn, Pout, Rs, ps, vs, ws, accs);
}

// Voxel keys as voxel_map.voxel_keys packs them: floor(p / voxel) + 2²⁰, clipped to 21 bits
// (a non-finite coordinate lands on 0).
constexpr int kBits = 21;
constexpr int64_t kOffset = int64_t(1) << 20;
constexpr int64_t kMax = (int64_t(1) << kBits) - 1;

inline int64_t axis_key(double v, double voxel) {
    const double f = std::floor(v / voxel);
    if (!std::isfinite(f)) return 0;
    const double k = f + double(kOffset);
    return k < 0.0 ? 0 : (k > double(kMax) ? kMax : int64_t(k));
}

inline int64_t pack_voxel(const double* q, double voxel) {  // voxel_map.voxel_keys of a point
    return (axis_key(q[0], voxel) << (2 * kBits)) | (axis_key(q[1], voxel) << kBits) |
           axis_key(q[2], voxel);
}

// Centroid of the points (and mean value) of every occupied voxel, voxels in ascending key
// order (as voxel_map.voxel_keys sorts), the sums taken in point order.
py::tuple voxel_centroids(const Arr& points, double voxel, const Arr& values, bool has_values) {
    const py::ssize_t n = points.size() / 3;
    const double* P = data_of(points, n, 3, "points");
    const double* V = has_values ? data_of(values, n, 1, "values") : nullptr;
    std::vector<int64_t> keys;
    std::vector<double> sums;  // x, y, z, value per slot
    std::vector<int64_t> counts;
    std::vector<py::ssize_t> order;
    {
        py::gil_scoped_release nogil;
        FlatMap<int64_t> slot_of{
            static_cast<size_t>(n)};  // voxel key → its row in keys/sums/counts
        keys.reserve(n);
        sums.reserve(4 * n);
        counts.reserve(n);
        for (py::ssize_t i = 0; i < n; ++i) {
            const double* p = P + 3 * i;
            const int64_t key = pack_voxel(p, voxel);
            bool added;
            const int64_t s = slot_of.find_or_insert(key, int64_t(keys.size()), added);
            if (added) {
                keys.push_back(key);
                counts.push_back(0);
                sums.insert(sums.end(), {0.0, 0.0, 0.0, 0.0});
            }
            sums[4 * s] += p[0];
            sums[4 * s + 1] += p[1];
            sums[4 * s + 2] += p[2];
            if (V) sums[4 * s + 3] += V[i];
            counts[s] += 1;
        }
        order.resize(keys.size());
        for (size_t s = 0; s < keys.size(); ++s) order[s] = py::ssize_t(s);
        std::sort(order.begin(), order.end(),
                  [&](py::ssize_t a, py::ssize_t b) { return keys[a] < keys[b]; });
    }
    const py::ssize_t m = py::ssize_t(order.size());
    py::array_t<double> cen({m, py::ssize_t(3)});
    py::array_t<double> val(m);
    py::array_t<int64_t> cnt(m);
    double* C = cen.mutable_data();
    double* W = val.mutable_data();
    int64_t* K = cnt.mutable_data();
    for (py::ssize_t o = 0; o < m; ++o) {
        const py::ssize_t s = order[o];
        const double c = double(counts[s]);
        C[3 * o] = sums[4 * s] / c;
        C[3 * o + 1] = sums[4 * s + 1] / c;
        C[3 * o + 2] = sums[4 * s + 2] / c;
        W[o] = sums[4 * s + 3] / c;
        K[o] = counts[s];
    }
    if (!has_values) return py::make_tuple(cen, py::none(), cnt);
    return py::make_tuple(cen, val, cnt);
}

// Smallest-eigenvalue unit eigenvector and ascending eigenvalues of a symmetric 3×3 matrix,
// by trigonometric eigenvalues (Smith, CACM 4(4), 1961), the vector as the
// largest cross product of two rows of C − λI.
void eig_sym3(const double c[6], double n_out[3], double lam_out[3]) {
    const double c00 = c[0], c01 = c[1], c02 = c[2], c11 = c[3], c12 = c[4], c22 = c[5];
    const double q = (c00 + c11 + c22) / 3.0;
    const double p1 = c01 * c01 + c02 * c02 + c12 * c12;
    const double p2 =
        (c00 - q) * (c00 - q) + (c11 - q) * (c11 - q) + (c22 - q) * (c22 - q) + 2.0 * p1;
    const double p = std::sqrt(std::max(p2 / 6.0, 1e-300));
    const double b00 = (c00 - q) / p, b11 = (c11 - q) / p, b22 = (c22 - q) / p;
    const double b01 = c01 / p, b02 = c02 / p, b12 = c12 / p;
    const double det = b00 * (b11 * b22 - b12 * b12) - b01 * (b01 * b22 - b12 * b02) +
                       b02 * (b01 * b12 - b11 * b02);
    const double phi = std::acos(std::min(1.0, std::max(-1.0, det / 2.0))) / 3.0;
    const double lam = q + 2.0 * p * std::cos(phi + 2.0 * M_PI / 3.0);
    const double lam_max = q + 2.0 * p * std::cos(phi);
    lam_out[0] = lam;
    lam_out[1] = 3.0 * q - lam - lam_max;
    lam_out[2] = lam_max;
    const Vec3 r0 = {c00 - lam, c01, c02}, r1 = {c01, c11 - lam, c12}, r2 = {c02, c12, c22 - lam};
    const Vec3 cands[3] = {cross(r0, r1), cross(r0, r2), cross(r1, r2)};
    int best = 0;
    double best_n = -1.0;
    for (int k = 0; k < 3; ++k) {
        const double v =
            cands[k].x * cands[k].x + cands[k].y * cands[k].y + cands[k].z * cands[k].z;
        if (v > best_n) {
            best_n = v;
            best = k;
        }
    }
    const double nv = std::sqrt(best_n);
    if (nv < 1e-300) {
        n_out[0] = 0.0, n_out[1] = 0.0, n_out[2] = 1.0;
        return;
    }
    n_out[0] = cands[best].x / nv, n_out[1] = cands[best].y / nv, n_out[2] = cands[best].z / nv;
}

// Planes through the k neighbours of each query (FAST-LIO2 h_share_model's esti_plane test):
// the k-th neighbour nearer than max_nn_dist2, every neighbour within plane_threshold of the
// total-least-squares plane, λ_mid/λ_max ≥ min_spread. Returns the query rows that pass,
// their unit normals, offsets (n·x + d = 0) and worst neighbour distances.
py::tuple fit_planes(const Arr& nbrs, const Arr& d2, double max_nn_dist2, double plane_threshold,
                     double min_spread) {
    const py::ssize_t m = d2.shape(0);
    const py::ssize_t k = d2.ndim() > 1 ? d2.shape(1) : 1;
    const double* N = data_of(nbrs, m * k, 3, "nbrs");
    const double* D = data_of(d2, m, k, "d2");
    std::vector<int64_t> idx;
    std::vector<double> normals, offsets, devs;
    {
        py::gil_scoped_release nogil;
        idx.reserve(m);
        normals.reserve(3 * m);
        offsets.reserve(m);
        devs.reserve(m);
        for (py::ssize_t i = 0; i < m; ++i) {
            bool near = true;
            for (py::ssize_t j = 0; j < k; ++j) near &= (D[i * k + j] <= max_nn_dist2);
            if (!near) continue;
            const double* X = N + 3 * k * i;
            double c[3] = {0.0, 0.0, 0.0};
            for (py::ssize_t j = 0; j < k; ++j)
                for (int a = 0; a < 3; ++a) c[a] += X[3 * j + a];
            for (double& v : c) v /= double(k);
            double cov[6] = {0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
            for (py::ssize_t j = 0; j < k; ++j) {
                const double x = X[3 * j] - c[0], y = X[3 * j + 1] - c[1], z = X[3 * j + 2] - c[2];
                cov[0] += x * x, cov[1] += x * y, cov[2] += x * z;
                cov[3] += y * y, cov[4] += y * z, cov[5] += z * z;
            }
            double n[3], lam[3];
            eig_sym3(cov, n, lam);
            const double d = -(n[0] * c[0] + n[1] * c[1] + n[2] * c[2]);
            double dev = 0.0;
            for (py::ssize_t j = 0; j < k; ++j) {
                const double e =
                    std::abs(X[3 * j] * n[0] + X[3 * j + 1] * n[1] + X[3 * j + 2] * n[2] + d);
                dev = std::max(dev, e);
            }
            const double spread = lam[1] / std::max(lam[2], 1e-300);
            if (!(dev <= plane_threshold) || !(spread >= min_spread)) continue;
            idx.push_back(i);
            normals.insert(normals.end(), {n[0], n[1], n[2]});
            offsets.push_back(d);
            devs.push_back(dev);
        }
    }
    const py::ssize_t g = py::ssize_t(idx.size());
    py::array_t<int64_t> I(g);
    py::array_t<double> Nn({g, py::ssize_t(3)}), Dd(g), Dv(g);
    std::copy(idx.begin(), idx.end(), I.mutable_data());
    std::copy(normals.begin(), normals.end(), Nn.mutable_data());
    std::copy(offsets.begin(), offsets.end(), Dd.mutable_data());
    std::copy(devs.begin(), devs.end(), Dv.mutable_data());
    return py::make_tuple(I, Nn, Dd, Dv);
}

// Eigen-decomposition of a symmetric 3×3 (upper triangle c = [xx, xy, xz, yy, yz, zz]) by
// cyclic Jacobi rotations: eigenvalues ascending in lam, unit eigenvectors as the rows of V.
void eigh3(const double c[6], double lam[3], double V[9]) {
    double A[3][3] = {{c[0], c[1], c[2]}, {c[1], c[3], c[4]}, {c[2], c[4], c[5]}};
    double E[3][3] = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
    for (int sweep = 0; sweep < 30; ++sweep) {
        const double off = A[0][1] * A[0][1] + A[0][2] * A[0][2] + A[1][2] * A[1][2];
        const double diag = A[0][0] * A[0][0] + A[1][1] * A[1][1] + A[2][2] * A[2][2];
        if (off <= 1e-30 * diag || off == 0.0) break;
        for (int p = 0; p < 2; ++p) {
            for (int q = p + 1; q < 3; ++q) {
                if (A[p][q] == 0.0) continue;
                const double theta = 0.5 * (A[q][q] - A[p][p]) / A[p][q];
                const double t =
                    (theta >= 0 ? 1.0 : -1.0) / (std::abs(theta) + std::sqrt(theta * theta + 1.0));
                const double cs = 1.0 / std::sqrt(t * t + 1.0), sn = t * cs;
                for (int k = 0; k < 3; ++k) {  // A ← Jᵀ A J
                    const double akp = A[k][p], akq = A[k][q];
                    A[k][p] = cs * akp - sn * akq;
                    A[k][q] = sn * akp + cs * akq;
                }
                for (int k = 0; k < 3; ++k) {
                    const double apk = A[p][k], aqk = A[q][k];
                    A[p][k] = cs * apk - sn * aqk;
                    A[q][k] = sn * apk + cs * aqk;
                }
                for (int k = 0; k < 3; ++k) {  // E ← E J (columns are eigenvectors)
                    const double ekp = E[k][p], ekq = E[k][q];
                    E[k][p] = cs * ekp - sn * ekq;
                    E[k][q] = sn * ekp + cs * ekq;
                }
            }
        }
    }
    int order[3] = {0, 1, 2};
    std::sort(order, order + 3, [&](int a, int b) { return A[a][a] < A[b][b]; });
    for (int i = 0; i < 3; ++i) {
        lam[i] = A[order[i]][order[i]];
        for (int k = 0; k < 3; ++k) V[3 * i + k] = E[k][order[i]];
    }
}

// The point-to-plane normal equations of one iteration, with what the scan cannot see taken
// out (see lio.matching for the derivation). Residual r = n·(R p + t) + d. A residual is kept
// by FAST-LIO2's s-test 1 − 0.9|r|/√range > s_test, or, with a position covariance P (3×3,
// may be empty), when |r| < gate·σ with σ² = nᵀPn: after a stretch the IMU carried, far walls
// must be able to pull the pose back by more than the s-test allows. H row [p × Rᵀn, n]
// (right perturbation R·Exp(δθ)); weights = prior (may be empty) × Cauchy(r / c) when
// robust > 0, c = max(robust, σ).
//
// With align_min > 0, the information of the position block, C = Σ w n nᵀ, is split along its
// eigenvectors u: A(u) = Σ w (n·u)² over the rows whose normal leans at least align_min along
// u (|n·u| ≥ align_min) is what the scan sees along u; the rest, from normals that only graze
// u, is plane-fit noise. Where the noise is the larger part, or A(u) is below weak_points (the
// axis of a plain gallery), the grazing rows lose their component along u ("noisy": what is
// left of it is the noise of a few thousand normals). The leaning rows of every direction
// keep the weight max(0, 1 − axis_points / A(u)): a few hundred points on a far wall count, a
// handful do not (a room's walls, thousands, keep 99 %). Returns HᵀWH (6×6), HᵀWr (6), the
// number of residuals, Σ 1/(1 + (r/c)²), the eigenvectors (rows, ascending), C's eigenvalues,
// A(u), the trust of each direction and whether it was noisy (1) or not (0).
py::tuple accumulate(const Arr& pts, const Arr& normals, const Arr& offsets, const Arr& sqrt_range,
                     const Arr& prior, const Arr& R, const Arr& t, double s_test, double robust,
                     double inlier_c, const Arr& pos_cov, double gate, double align_min,
                     double axis_points, double weak_points) {
    const py::ssize_t g = offsets.size();
    const double* X = data_of(pts, g, 3, "pts");
    const double* Nn = data_of(normals, g, 3, "normals");
    const double* Dd = offsets.data();
    const double* S = data_of(sqrt_range, g, 1, "sqrt_range");
    const double* W = prior.size() ? data_of(prior, g, 1, "prior") : nullptr;
    const double* Rm = data_of(R, 3, 3, "R");
    const double* tv = data_of(t, 1, 3, "t");
    const double* Pc = pos_cov.size() ? data_of(pos_cov, 3, 3, "pos_cov") : nullptr;
    double hth[36] = {0.0};
    double htz[6] = {0.0};
    double lam[3] = {0.0, 0.0, 0.0}, V[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
    double aligned[3] = {0.0, 0.0, 0.0}, trust[3] = {1.0, 1.0, 1.0};
    bool noisy[3] = {false, false, false};
    int64_t count = 0;
    double inliers = 0.0;
    {
        py::gil_scoped_release nogil;
        // Pass 1: the residuals kept and their weights; the position block's information.
        std::vector<py::ssize_t> rows;
        std::vector<double> res, wts;
        rows.reserve(g), res.reserve(g), wts.reserve(g);
        double C[6] = {0.0};
        for (py::ssize_t i = 0; i < g; ++i) {
            const Vec3 p = {X[3 * i], X[3 * i + 1], X[3 * i + 2]};
            const Vec3 n = {Nn[3 * i], Nn[3 * i + 1], Nn[3 * i + 2]};
            const Vec3 q = matvec(Rm, p);
            const double r =
                n.x * (q.x + tv[0]) + n.y * (q.y + tv[1]) + n.z * (q.z + tv[2]) + Dd[i];
            double sigma = 0.0;
            if (Pc) {
                const Vec3 pn = matvec(Pc, n);
                sigma = std::sqrt(std::max(0.0, n.x * pn.x + n.y * pn.y + n.z * pn.z));
            }
            const bool s_ok = 1.0 - 0.9 * std::abs(r) / S[i] > s_test;
            if (!(s_ok || std::abs(r) < gate * sigma)) continue;
            double w = W ? W[i] : 1.0;
            if (robust > 0.0) {
                const double c = std::max(robust, sigma);
                w *= 1.0 / (1.0 + (r / c) * (r / c));
            }
            rows.push_back(i), res.push_back(r), wts.push_back(w);
            C[0] += w * n.x * n.x, C[1] += w * n.x * n.y, C[2] += w * n.x * n.z;
            C[3] += w * n.y * n.y, C[4] += w * n.y * n.z, C[5] += w * n.z * n.z;
            inliers += 1.0 / (1.0 + (r / inlier_c) * (r / inlier_c));
        }
        count = int64_t(rows.size());
        // Pass 2: what each eigen-direction of C really sees.
        if (align_min > 0.0 && count) {
            eigh3(C, lam, V);
            for (size_t j = 0; j < rows.size(); ++j) {
                const double* n = Nn + 3 * rows[j];
                for (int k = 0; k < 3; ++k) {
                    const double a = n[0] * V[3 * k] + n[1] * V[3 * k + 1] + n[2] * V[3 * k + 2];
                    if (std::abs(a) >= align_min) aligned[k] += wts[j] * a * a;
                }
            }
            for (int k = 0; k < 3; ++k) {
                noisy[k] = aligned[k] < std::max(lam[k] - aligned[k], weak_points);
                trust[k] = aligned[k] > axis_points ? 1.0 - axis_points / aligned[k] : 0.0;
            }
        }
        // Pass 3: the normal equations.
        for (size_t j = 0; j < rows.size(); ++j) {
            const py::ssize_t i = rows[j];
            const Vec3 p = {X[3 * i], X[3 * i + 1], X[3 * i + 2]};
            const Vec3 n = {Nn[3 * i], Nn[3 * i + 1], Nn[3 * i + 2]};
            Vec3 m = n;  // the normal as the position Jacobian sees it
            double w = wts[j];
            for (int k = 0; k < 3 && align_min > 0.0; ++k) {
                const double* u = V + 3 * k;
                const double a = n.x * u[0] + n.y * u[1] + n.z * u[2];
                if (std::abs(a) >= align_min) {
                    w *= trust[k];
                } else if (noisy[k]) {
                    const double b = m.x * u[0] + m.y * u[1] + m.z * u[2];
                    m = {m.x - b * u[0], m.y - b * u[1], m.z - b * u[2]};
                }
            }
            if (w == 0.0) continue;
            const Vec3 rtn = {Rm[0] * n.x + Rm[3] * n.y + Rm[6] * n.z,
                              Rm[1] * n.x + Rm[4] * n.y + Rm[7] * n.z,
                              Rm[2] * n.x + Rm[5] * n.y + Rm[8] * n.z};
            const Vec3 a = cross(p, rtn);
            const double h[6] = {a.x, a.y, a.z, m.x, m.y, m.z};
            const double r = res[j];
            for (int u = 0; u < 6; ++u) {
                const double wh = w * h[u];
                for (int v = u; v < 6; ++v) hth[6 * u + v] += wh * h[v];
                htz[u] += wh * r;
            }
        }
        for (int u = 0; u < 6; ++u)
            for (int v = 0; v < u; ++v) hth[6 * u + v] = hth[6 * v + u];
    }
    py::array_t<double> H({py::ssize_t(6), py::ssize_t(6)}), z(6),
        dirs({py::ssize_t(3), py::ssize_t(3)}), eig(3), seen(3), tr(3), nz(3);
    std::copy(hth, hth + 36, H.mutable_data());
    std::copy(htz, htz + 6, z.mutable_data());
    std::copy(V, V + 9, dirs.mutable_data());
    std::copy(lam, lam + 3, eig.mutable_data());
    std::copy(aligned, aligned + 3, seen.mutable_data());
    std::copy(trust, trust + 3, tr.mutable_data());
    for (int k = 0; k < 3; ++k) nz.mutable_data()[k] = noisy[k] ? 1.0 : 0.0;
    return py::make_tuple(H, z, count, inliers, dirs, eig, seen, tr, nz);
}

// The points a scan registers (scan.preprocess): finite, 0 < r² in [blind², max_range²] (r²
// of the float32 point in float64), a Livox tag whose bits 4-5 are 00 or 01 (when asked), a
// finite time; then every n-th of those. Returns float64 points, absolute times, intensity.
py::tuple select_points(const carray<float>& pts, const carray<float>& offsets,
                        const carray<float>& intensity, const carray<uint8_t>& tag, double t0,
                        double blind, double max_range, bool drop_noise_tags, int64_t every_nth) {
    const py::ssize_t n = offsets.size();
    if (pts.size() != 3 * n || intensity.size() != n || tag.size() != n)
        throw std::invalid_argument("select_points: fields of different lengths");
    const float* P = pts.data();
    const float* O = offsets.data();
    const float* I = intensity.data();
    const uint8_t* T = tag.data();
    std::vector<py::ssize_t> keep;
    {
        py::gil_scoped_release nogil;
        keep.reserve(n);
        const double lo = blind * blind, hi = max_range * max_range;
        int64_t seen = 0;
        const int64_t step = std::max<int64_t>(every_nth, 1);
        for (py::ssize_t i = 0; i < n; ++i) {
            const double x = P[3 * i], y = P[3 * i + 1], z = P[3 * i + 2];
            const double r2 = (x * x + y * y) + z * z;
            if (!(std::isfinite(r2) && r2 >= lo && r2 <= hi && r2 > 0.0)) continue;
            if (drop_noise_tags && (T[i] & 0x30) != 0x00 && (T[i] & 0x30) != 0x10) continue;
            if (!std::isfinite(O[i])) continue;
            if (seen++ % step == 0) keep.push_back(i);
        }
    }
    const py::ssize_t k = py::ssize_t(keep.size());
    py::array_t<double> out_p({k, py::ssize_t(3)}), out_t(k);
    py::array_t<float> out_i(k);
    double* OP = out_p.mutable_data();
    double* OT = out_t.mutable_data();
    float* OI = out_i.mutable_data();
    for (py::ssize_t j = 0; j < k; ++j) {
        const py::ssize_t i = keep[j];
        OP[3 * j] = P[3 * i], OP[3 * j + 1] = P[3 * i + 1], OP[3 * j + 2] = P[3 * i + 2];
        OT[j] = t0 + double(O[i]);
        OI[j] = I[i];
    }
    return py::make_tuple(out_p, out_t, out_i);
}

// livox CustomMsg points (offset_time u32 ns, x y z f32, reflectivity tag line u8; 19 bytes
// apart in ROS1, 20 in CDR) → the LidarScan arrays in one pass, dropping non-returns exactly
// as codec._valid_mask does for PointCloud2 (0 < x²+y²+z² < inf, in float32).
template <typename T>
inline T load(const uint8_t* p, bool swap) {
    T v;
    std::memcpy(&v, p, sizeof(T));
    if (swap) {
        uint8_t b[sizeof(T)];
        std::memcpy(b, &v, sizeof(T));
        std::reverse(b, b + sizeof(T));
        std::memcpy(&v, b, sizeof(T));
    }
    return v;
}

py::tuple custom_points(const py::buffer& buf, py::ssize_t offset, py::ssize_t n,
                        py::ssize_t stride, bool big_endian) {
    const py::buffer_info info = buf.request();
    if (offset < 0 || n < 0 || stride < 19 || (n > 0 && offset + (n - 1) * stride + 19 > info.size))
        throw std::invalid_argument("CustomMsg points run past the message");
    const uint8_t* base = static_cast<const uint8_t*>(info.ptr) + offset;
    py::array_t<float> pts({n, py::ssize_t(3)});
    py::array_t<float> off(n), inten(n);
    py::array_t<uint8_t> tag(n), line(n);
    float* P = pts.mutable_data();
    float* O = off.mutable_data();
    float* I = inten.mutable_data();
    uint8_t* T = tag.mutable_data();
    uint8_t* L = line.mutable_data();
    py::ssize_t kept = 0;
    {
        py::gil_scoped_release nogil;
        for (py::ssize_t i = 0; i < n; ++i) {
            const uint8_t* p = base + i * stride;
            const float x = load<float>(p + 4, big_endian), y = load<float>(p + 8, big_endian),
                        z = load<float>(p + 12, big_endian);
            const float r2 = x * x + y * y + z * z;
            if (!(r2 > 0.0f && r2 < std::numeric_limits<float>::infinity())) continue;
            P[3 * kept] = x, P[3 * kept + 1] = y, P[3 * kept + 2] = z;
            O[kept] = float(double(load<uint32_t>(p, big_endian)) * 1e-9);
            I[kept] = float(p[16]);
            T[kept] = p[17];
            L[kept] = p[18];
            ++kept;
        }
    }
    if (kept < n) {
        pts.resize({kept, py::ssize_t(3)});
        for (auto* a : {&off, &inten}) a->resize({kept});
        for (auto* a : {&tag, &line}) a->resize({kept});
    }
    return py::make_tuple(pts, off, inten, tag, line);
}

// Exact k-nearest-neighbour index over the thinned map (one point per map voxel), the
// table voxel_map.VoxelMap searches. Points live in cells of 2×2×2 map voxels
// (≤ 8 each) in an open-addressing hash, so an insertion or a removal touches one cell and
// nothing is ever rebuilt (the role of FAST-LIO2's ikd-Tree, Cai et al. arXiv 2102.10808,
// laid out like Faster-LIO's iVox, Bai et al. RA-L 2022, but searched exactly: rings of cells
// around the query's cell are visited until the k-th distance is below the distance to
// everything not yet visited).
class VoxelIndex {
public:
    explicit VoxelIndex(double voxel) : voxel_(voxel), side_(2.0 * voxel), table_(1024) {}

    // Insert world points under the thinning rule (voxel_map.VoxelMap.insert): among new
    // points sharing a voxel the one nearest its centre (the first on ties); into an empty
    // voxel it enters with count 1; into a held one, "mean" moves the point by
    // 1/(min(count, cap − 1) + 1) of the difference (count capped at cap), "nearest" keeps
    // whichever is nearer the centre (with its intensity). Returns the number of new voxels.
    int64_t insert(const Arr& points, const carray<float>& intensity, bool mean, int32_t mean_cap) {
        const py::ssize_t n = points.size() / 3;
        const double* P = data_of(points, n, 3, "points");
        if (intensity.size() != n) throw std::invalid_argument("intensity: one per point");
        const float* I = intensity.data();
        int64_t added = 0;
        py::gil_scoped_release nogil;
        // the best point per voxel of this batch: its index and distance² to the centre
        struct Best {
            py::ssize_t i;
            double d;
        };
        FlatMap<Best> best{static_cast<size_t>(n)};
        for (py::ssize_t i = 0; i < n; ++i) {
            const double d = centre_dist2(P + 3 * i);
            bool first;
            Best& b = best.find_or_insert(pack_voxel(P + 3 * i, voxel_), {i, d}, first);
            if (!first && d < b.d) b = {i, d};
        }
        best.for_each([&](int64_t key, const Best& b) {
            const py::ssize_t i = b.i;
            int64_t ck;
            int slot;
            split(key, ck, slot);
            int32_t c = find(ck);
            if (c < 0) c = add_cell(ck);
            Cell& cell = cells_[c];
            double* mp = cell.p + 3 * slot;
            if (!(cell.mask & (1u << slot))) {
                if (cell.mask == 0) --dead_;
                cell.mask |= 1u << slot;
                std::copy(P + 3 * i, P + 3 * i + 3, mp);
                cell.inten[slot] = I[i];
                cell.count[slot] = 1;
                ++size_, ++added;
            } else if (mean) {
                const double w = 1.0 / (double(std::min(cell.count[slot], mean_cap - 1)) + 1.0);
                for (int a = 0; a < 3; ++a) mp[a] += w * (P[3 * i + a] - mp[a]);
                cell.count[slot] = std::min(cell.count[slot] + 1, mean_cap);
            } else if (b.d < centre_dist2(mp)) {
                std::copy(P + 3 * i, P + 3 * i + 3, mp);
                cell.inten[slot] = I[i];
            }
        });
        return added;
    }

    // Remove the points outside the cube |x − centre|∞ ≤ half; returns them and their
    // intensities (voxel_map.VoxelMap.follow archives them).
    py::tuple crop(const Arr& centre, double half) {
        const double* c = data_of(centre, 1, 3, "centre");
        std::vector<double> pts;
        std::vector<float> inten;
        {
            py::gil_scoped_release nogil;
            for (Cell& cell : cells_) {
                for (uint32_t mask = cell.mask; mask; mask &= mask - 1) {
                    const int s = __builtin_ctz(mask);
                    const double* q = cell.p + 3 * s;
                    if (std::abs(q[0] - c[0]) <= half && std::abs(q[1] - c[1]) <= half &&
                        std::abs(q[2] - c[2]) <= half)
                        continue;
                    pts.insert(pts.end(), q, q + 3);
                    inten.push_back(cell.inten[s]);
                    cell.mask &= ~(1u << s);
                    --size_;
                    if (cell.mask == 0) ++dead_;
                }
            }
            if (dead_ > 1024 && dead_ > live_cells()) compact();
        }
        const py::ssize_t k = py::ssize_t(inten.size());
        py::array_t<double> P({k, py::ssize_t(3)});
        py::array_t<float> I(k);
        std::copy(pts.begin(), pts.end(), P.mutable_data());
        std::copy(inten.begin(), inten.end(), I.mutable_data());
        return py::make_tuple(P, I);
    }

    // The whole table in ascending voxel-key order (voxel_map.voxel_keys): keys,
    // points, intensities, observation counts.
    py::tuple table() const {
        struct Row {
            int64_t key;
            int32_t cell;
            int slot;
        };
        std::vector<Row> rows;
        rows.reserve(size_);
        for (size_t c = 0; c < cells_.size(); ++c) {
            const int64_t k = cells_[c].key;
            const int64_t ci = (k >> (2 * kBits)) & kMax, cj = (k >> kBits) & kMax, cl = k & kMax;
            for (uint32_t mask = cells_[c].mask; mask; mask &= mask - 1) {
                const int s = __builtin_ctz(mask);
                const int64_t key = (((ci << 1) | (s & 1)) << (2 * kBits)) |
                                    (((cj << 1) | ((s >> 1) & 1)) << kBits) |
                                    ((cl << 1) | (s >> 2));
                rows.push_back({key, int32_t(c), s});
            }
        }
        std::sort(rows.begin(), rows.end(),
                  [](const Row& a, const Row& b) { return a.key < b.key; });
        const py::ssize_t n = py::ssize_t(rows.size());
        py::array_t<int64_t> K(n);
        py::array_t<double> P({n, py::ssize_t(3)});
        py::array_t<float> I(n);
        py::array_t<int32_t> C(n);
        for (py::ssize_t o = 0; o < n; ++o) {
            const Cell& cell = cells_[rows[o].cell];
            const int s = rows[o].slot;
            K.mutable_data()[o] = rows[o].key;
            std::copy(cell.p + 3 * s, cell.p + 3 * s + 3, P.mutable_data() + 3 * o);
            I.mutable_data()[o] = cell.inten[s];
            C.mutable_data()[o] = cell.count[s];
        }
        return py::make_tuple(K, P, I, C);
    }

    // (M, k, 3) neighbours and (M, k) squared distances, ascending, exact for every row whose
    // k-th neighbour is within max_d2; other rows have a k-th distance beyond max_d2 too (or
    // inf, point 0, where fewer than k were found), so the callers reject the same rows.
    // max_d2 also bounds the work per query (rings out to √max_d2); with inf, a query far
    // from the map visits every cell between.
    py::tuple knn(const Arr& queries, int k, double max_d2) const {
        if (k < 1 || k > 32) throw std::invalid_argument("k must be in 1..32");
        const py::ssize_t m = queries.size() / 3;
        const double* Q = data_of(queries, m, 3, "queries");
        py::array_t<double> pts({m, py::ssize_t(k), py::ssize_t(3)});
        py::array_t<double> d2({m, py::ssize_t(k)});
        double* OP = pts.mutable_data();
        double* OD = d2.mutable_data();
        {
            py::gil_scoped_release nogil;
            for (py::ssize_t i = 0; i < m; ++i)
                query(Q + 3 * i, k, max_d2, OP + 3 * k * i, OD + k * i);
        }
        return py::make_tuple(pts, d2);
    }

    py::ssize_t size() const { return size_; }

private:
    struct Cell {
        int64_t key;
        uint32_t mask;
        double p[24];  // the slots' points, slot = (i & 1) | (j & 1) << 1 | (k & 1) << 2
        float inten[8];
        int32_t count[8];
    };

    double centre_dist2(const double* q) const {  // |q − voxel centre|²
        double e[3];
        for (int a = 0; a < 3; ++a) e[a] = q[a] - (std::floor(q[a] / voxel_) + 0.5) * voxel_;
        return (e[0] * e[0] + e[1] * e[1]) + e[2] * e[2];
    }

    void split(int64_t key, int64_t& cell_key, int& slot) const {
        const int64_t i = (key >> (2 * kBits)) & kMax, j = (key >> kBits) & kMax, l = key & kMax;
        cell_key = ((i >> 1) << (2 * kBits)) | ((j >> 1) << kBits) | (l >> 1);
        slot = int((i & 1) | ((j & 1) << 1) | ((l & 1) << 2));
    }

    int32_t find(int64_t ck) const {  // the table holds the keys: no cell is touched
        const int32_t* c = table_.find(ck);
        return c ? *c : -1;
    }

    int32_t add_cell(int64_t ck) {
        const int32_t c = int32_t(cells_.size());
        cells_.push_back(Cell{ck, 0u, {}, {}, {}});
        ++dead_;  // empty until insert() fills a slot
        table_[ck] = c;
        extend_bounds(ck);
        return c;
    }

    void extend_bounds(int64_t ck) {  // the box of cell indices the ring search may stop at
        const int64_t a[3] = {(ck >> (2 * kBits)) & kMax, (ck >> kBits) & kMax, ck & kMax};
        for (int d = 0; d < 3; ++d)
            lo_[d] = std::min(lo_[d], a[d]), hi_[d] = std::max(hi_[d], a[d]);
    }

    int64_t live_cells() const { return int64_t(cells_.size()) - dead_; }

    void compact() {  // drop empty cells (the window moved on), shrink the bounds
        std::vector<Cell> keep;
        keep.reserve(size_t(live_cells()));
        for (const Cell& c : cells_)
            if (c.mask) keep.push_back(c);
        cells_.swap(keep);
        dead_ = 0;
        table_.clear(std::max<size_t>(cells_.size(), 512));
        for (int d = 0; d < 3; ++d) lo_[d] = kMax, hi_[d] = 0;
        for (size_t c = 0; c < cells_.size(); ++c) {
            table_[cells_[c].key] = int32_t(c);
            extend_bounds(cells_[c].key);
        }
    }

    void query(const double* q, int k, double max_d2, double* out_p, double* out_d) const {
        double bd[32];  // best squared distances (ascending) and their points
        const double* bp[32];
        int found = 0;
        if (!std::isfinite(q[0] + q[1] + q[2])) {  // a diverged state: no neighbours, no hang
            for (int j = 0; j < k; ++j) {
                out_d[j] = std::numeric_limits<double>::infinity();
                out_p[3 * j] = out_p[3 * j + 1] = out_p[3 * j + 2] = 0.0;
            }
            return;
        }
        int64_t c0[3];
        double margin = std::numeric_limits<double>::infinity();
        for (int a = 0; a < 3; ++a) {
            c0[a] = axis_key(q[a], voxel_) >> 1;
            const double lo = (double(c0[a] * 2) - double(kOffset)) * voxel_;
            margin = std::min(margin, std::min(q[a] - lo, lo + side_ - q[a]));
        }
        margin = std::max(margin, 0.0);
        for (int64_t r = 0;; ++r) {
            for (int64_t dx = -r; dx <= r; ++dx) {
                for (int64_t dy = -r; dy <= r; ++dy) {
                    const bool edge = (dx == -r || dx == r || dy == -r || dy == r);
                    for (int64_t dz = -r; dz <= r; dz += (edge ? 1 : 2 * r)) {
                        visit(c0[0] + dx, c0[1] + dy, c0[2] + dz, q, k, max_d2, bd, bp, found);
                    }
                }
            }
            // Everything unvisited is at least this far: stop once the k-th is nearer, or
            // once nothing within max_d2 can be left, or the rings cover the whole map.
            const double lb = double(r) * side_ + margin;
            if (found == k && bd[k - 1] <= lb * lb) break;
            if (lb * lb > max_d2) break;
            bool covers = true;
            for (int a = 0; a < 3; ++a) covers &= (c0[a] - r <= lo_[a] && c0[a] + r >= hi_[a]);
            if (covers) break;
        }
        for (int j = 0; j < k; ++j) {
            if (j < found) {
                out_d[j] = bd[j];
                std::copy(bp[j], bp[j] + 3, out_p + 3 * j);
            } else {
                out_d[j] = std::numeric_limits<double>::infinity();
                out_p[3 * j] = out_p[3 * j + 1] = out_p[3 * j + 2] = 0.0;
            }
        }
    }

    void visit(int64_t i, int64_t j, int64_t l, const double* q, int k, double max_d2, double* bd,
               const double** bp, int& found) const {
        if (i < 0 || j < 0 || l < 0 || i > kMax || j > kMax || l > kMax) return;
        // Skip a cell whose box is farther than the k-th best or than max_d2 (a row whose
        // k-th neighbour is beyond max_d2 is rejected whichever far points it gets).
        const int64_t cc[3] = {i, j, l};
        double b2 = 0.0;
        for (int a = 0; a < 3; ++a) {
            const double lo = (double(cc[a] * 2) - double(kOffset)) * voxel_;
            const double e = std::max({lo - q[a], q[a] - lo - side_, 0.0});
            b2 += e * e;
        }
        if (b2 > max_d2 || (found == k && b2 >= bd[k - 1])) return;
        const int32_t c = find((i << (2 * kBits)) | (j << kBits) | l);
        if (c < 0) return;
        const Cell& cell = cells_[c];
        for (uint32_t mask = cell.mask; mask; mask &= mask - 1) {
            const int s = __builtin_ctz(mask);
            const double* p = cell.p + 3 * s;
            const double dx = p[0] - q[0], dy = p[1] - q[1], dz = p[2] - q[2];
            const double d = dx * dx + dy * dy + dz * dz;
            if (found == k && d >= bd[k - 1]) continue;
            int at = found < k ? found++ : k - 1;
            while (at > 0 && bd[at - 1] > d) {
                bd[at] = bd[at - 1];
                bp[at] = bp[at - 1];
                --at;
            }
            bd[at] = d;
            bp[at] = p;
        }
    }

    double voxel_, side_;
    std::vector<Cell> cells_;
    FlatMap<int32_t> table_;  // cell key → index into cells_
    py::ssize_t size_ = 0;
    int64_t dead_ = 0;
    int64_t lo_[3] = {kMax, kMax, kMax}, hi_[3] = {0, 0, 0};
};

}  // namespace

PYBIND11_MODULE(_core, m) {
    m.doc() = "luojia-map compiled per-point kernels (numpy references in tests/reference)";
    m.def("deskew", &deskew, "Backward-propagation undistortion to the scan end (IMU frame).");
    m.def("voxel_centroids", &voxel_centroids, py::arg("points"), py::arg("voxel"),
          py::arg("values"), py::arg("has_values"), "Per-voxel centroids, sorted by key.");
    m.def("fit_planes", &fit_planes, "Neighbour planes that pass the validity tests.");
    m.def("accumulate", &accumulate, "Point-to-plane normal equations of one iteration.");
    m.def("propagate", &propagate, "IESKF forward propagation over IMU knots.");
    m.def("select_points", &select_points, "The points a scan registers (scan.preprocess).");
    m.def("custom_points", &custom_points, py::arg("buf"), py::arg("offset"), py::arg("n"),
          py::arg("stride"), py::arg("big_endian"), "livox CustomMsg points, returns only.");
    py::class_<VoxelIndex>(m, "VoxelIndex", "The thinned map table with exact k-NN.")
        .def(py::init<double>(), py::arg("voxel"))
        .def("insert", &VoxelIndex::insert, py::arg("points"), py::arg("intensity"),
             py::arg("mean"), py::arg("mean_cap"))
        .def("crop", &VoxelIndex::crop, py::arg("centre"), py::arg("half"))
        .def("table", &VoxelIndex::table)
        .def("knn", &VoxelIndex::knn, py::arg("queries"), py::arg("k"), py::arg("max_d2"))
        .def("__len__", &VoxelIndex::size);
}
