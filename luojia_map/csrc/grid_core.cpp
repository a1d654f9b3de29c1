// Occupancy ray casting core (the model: luojia_map/grid/occupancy.py; the numpy reference the
// tests compare it with by stated tolerances: tests/reference/occupancy.py).
//
// One scan is integrated in two calls so the pool can grow in Python in between:
//   cast_points - finite filter, max_range truncation, ray selection, distance-band
//                 thinning, ray sampling, the scan's cell sets (hit wins over miss, one
//                 update per cell: OctoMap's insertPointCloud KeySet rule, Hornung et al.,
//                 Autonomous Robots 34(3), 2013) and the blocks the pool still lacks;
//   apply_scan  - the clamped log-odds updates (eqs. 2-4 of the same paper) into the pool.
// Both release the GIL for all of their work, so the grid runs beside the estimator.
//
// Arithmetic: a return's cell is floor(p · (1/res)) in float64, exactly the key OctoMap's
// coordToKey (and OccupancyGrid.keys_of) gives it. Rays are sampled in float32 cell units
// relative to a corner of the scan's box, where the compiler may fuse the multiply-adds: a
// sample within rounding of a cell face lands in either cell, which only decides which of
// two neighbouring cells a ray clears, never makes a return's cell free.

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <limits>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "flat_map.hpp"

namespace py = pybind11;

namespace {

constexpr int64_t kKeyOffset = int64_t(1) << 15;  // OctoMap's tree_max_val
constexpr int kBlockBits = 4;                     // 16^3-cell blocks, as the Python pool
constexpr int64_t kBlockMask = (int64_t(1) << kBlockBits) - 1;
constexpr int64_t kBlockCells = int64_t(1) << (3 * kBlockBits);
constexpr int64_t kDenseBoxCells = int64_t(1) << 26;   // byte flags up to 64 MB, then a hash
constexpr int64_t kDenseBoxBlocks = int64_t(1) << 20;  // block memo as an array up to this

// Cell flags of the scan-local box.
constexpr uint8_t kEndpoint = 1;  // a return (hit or truncated) lies in the cell: never free
constexpr uint8_t kHit = 2;       // a non-truncated return lies in the cell
constexpr uint8_t kFree = 4;      // a ray sample lies in the cell
constexpr uint8_t kVoid = 8;      // seen through: a ray sample short of its return's margin
constexpr uint8_t kNearHit = 16;  // next to a cell this scan hit: never seen through by it

// occupancy.pack_keys: x high, z low; two's complement like numpy's int64 shifts.
inline int64_t pack3(int64_t x, int64_t y, int64_t z) {
    return static_cast<int64_t>((static_cast<uint64_t>(x) << 32) |
                                (static_cast<uint64_t>(y) << 16) | static_cast<uint64_t>(z));
}

inline int64_t floor_shift(int64_t v) {
    return v >= 0 ? v >> kBlockBits : -((-v + kBlockMask) >> kBlockBits);
}

using luojia::FlatMap;

// Flag address of a cell of the scan-local box. (An 8×8×8-brick layout was tried for
// locality along rays: no faster, measured on lab and cave.)
struct BoxIndex {
    explicit BoxIndex(const int64_t dims[3]) : s0(dims[1] * dims[2]), s1(dims[2]) {}
    int64_t operator()(int64_t x, int64_t y, int64_t z) const { return z + x * s0 + y * s1; }
    int64_t s0, s1;
};

// Flags of the scan-local box: a byte array kept per thread from scan to scan and handed
// back zeroed (only the cells a scan touched are cleared; a fresh zeroed array per scan
// cost ~1.3 ms of page faults on a cave scan's ~10 MB box), or a hash for boxes over 64 MB.
class DenseFlags {
public:
    explicit DenseFlags(int64_t n) : p_(scratch()) {
        if (p_.size() < static_cast<size_t>(n)) p_.assign(static_cast<size_t>(n), 0);
    }
    uint8_t& operator[](int64_t i) { return p_[static_cast<size_t>(i)]; }

private:
    static std::vector<uint8_t>& scratch() {
        static thread_local std::vector<uint8_t> buf;
        return buf;
    }
    std::vector<uint8_t>& p_;
};

class SparseFlags {
public:
    explicit SparseFlags(size_t expected) : m_(expected) {}
    uint8_t& operator[](int64_t i) { return m_[i]; }

private:
    FlatMap<uint8_t> m_;
};

struct Coord {
    int32_t x, y, z;  // cell in the scan-local box
};

struct Cell {
    int32_t block;   // index into ScanCells::block_keys
    uint16_t local;  // x | y << 4 | z << 8 inside the block, as the Python pool
};

struct Segment {
    int32_t ray;
    float t0, t1;
};

}  // namespace

// The cells one scan updates, between cast_points and apply_scan.
struct ScanCells {
    int64_t num_points = 0;  // finite returns cast
    bool in_range = true;
    bool applied = false;
    std::vector<int64_t> block_keys;                 // blocks the scan touches, packed block keys
    std::vector<int64_t> missing_free, missing_hit;  // ascending
    std::vector<Cell> free_cells, hit_cells;
    std::vector<Cell> void_cells;  // seen through (a subset of free_cells): dynamic evidence
};

namespace {

// The direction bin of a float32 unit vector on a cube map with n × n cells per face.
inline int64_t direction_bin(const float* u, int64_t n, float half_n) {
    const float a0 = std::fabs(u[0]), a1 = std::fabs(u[1]), a2 = std::fabs(u[2]);
    int major = 0;
    float amax = a0;
    if (a1 > amax) {
        major = 1;
        amax = a1;
    }
    if (a2 > amax) major = 2;
    const float m = u[major];
    const float am = std::fabs(m);
    const float uu = u[(major + 1) % 3] / am;
    const float vv = u[(major + 2) % 3] / am;
    const int64_t iu = std::clamp<int64_t>(static_cast<int64_t>((uu + 1.0f) * half_n), 0, n - 1);
    const int64_t iv = std::clamp<int64_t>(static_cast<int64_t>((vv + 1.0f) * half_n), 0, n - 1);
    const int64_t face = 2 * major + (m < 0 ? 1 : 0);
    return (face * n + iu) * n + iv;
}

struct CastInput {
    const double* ends;   // (N, 3) world returns, max_range-truncated
    const uint8_t* far;   // (N,) truncated returns (numpy bool: 0 / 1)
    const float* length;  // (N,) float32 |float32(ends / res - origin / res)|
    int64_t n;
    double origin[3];
    double inv;
    double free_ray_voxel;
    float step;
    const int64_t* bkeys;  // sorted block keys of the pool
    int64_t nbkeys;
    float void_margin;    // cells: a sample this close to its ray's return is not seen through,
    float void_fraction;  // nor one in this last share of the ray (a surface it grazes)
    int near_hit;         // cells: no ray of a scan sees through this near one of its hits
};

// Rays for free space: the first return of each free_ray_voxel cell. Its packed cell key
// breaks length ties in segments(), so the choice does not depend on the point order. The
// cells are deduplicated in an array over their box when it is small and the packing is
// one-to-one (it is not beyond 16 bits in y or z, where cells merge: harmless, fewer rays).
void select_rays(const CastInput& in, std::vector<int32_t>& rays, std::vector<int64_t>& tie) {
    const int64_t n = in.n;
    auto cell = [&](int64_t i, int a) {
        return static_cast<int64_t>(std::floor(in.ends[3 * i + a] / in.free_ray_voxel));
    };
    int64_t cmin[3], cmax[3];
    for (int a = 0; a < 3; ++a) {
        cmin[a] = std::numeric_limits<int64_t>::max();
        cmax[a] = std::numeric_limits<int64_t>::min();
    }
    for (int64_t i = 0; i < n; ++i)
        for (int a = 0; a < 3; ++a) {
            const int64_t c = cell(i, a);
            cmin[a] = std::min(cmin[a], c);
            cmax[a] = std::max(cmax[a], c);
        }
    const int64_t ex = cmax[0] - cmin[0] + 1, ey = cmax[1] - cmin[1] + 1,
                  ez = cmax[2] - cmin[2] + 1;
    const bool dense = ey <= 65536 && ez <= 65536 && ex <= (int64_t(1) << 22) &&
                       ex * ey * ez <= std::max<int64_t>(4 * n, 1 << 16);
    std::vector<int32_t> grid(dense ? static_cast<size_t>(ex * ey * ez) : 0, -1);
    FlatMap<int32_t> first(dense ? 0 : static_cast<size_t>(n));
    for (int64_t i = 0; i < n; ++i) {
        const int64_t x = cell(i, 0) - cmin[0], y = cell(i, 1) - cmin[1], z = cell(i, 2) - cmin[2];
        bool inserted;
        if (dense) {
            int32_t& f = grid[static_cast<size_t>((x * ey + y) * ez + z)];
            inserted = f < 0;
            if (inserted) f = static_cast<int32_t>(i);
        } else {
            first.find_or_insert(pack3(x, y, z), static_cast<int32_t>(i), inserted);
        }
        if (inserted) {
            rays.push_back(static_cast<int32_t>(i));
            tie.push_back(pack3(x, y, z));
        }
    }
}

// Distance-band thinning (OccupancyGrid's docstring): band [a, b) cells is cast by the longest
// ray of each direction bin of 0.7 / b rad, until a band would keep more than half of the
// rays; from there every ray is cast to its end.
std::vector<Segment> segments(const std::vector<float>& unit, const std::vector<float>& len,
                              const std::vector<int64_t>& tie) {
    std::vector<Segment> segs;
    std::vector<int32_t> cur(len.size()), alive;
    for (size_t r = 0; r < len.size(); ++r) cur[r] = static_cast<int32_t>(r);
    float inner = 0.0f, outer = 8.0f;
    while (true) {
        alive.clear();
        for (int32_t r : cur)
            if (len[r] > inner) alive.push_back(r);
        if (alive.empty()) break;
        const double alpha = 0.7 / static_cast<double>(outer);
        const int64_t nb = static_cast<int64_t>(std::ceil(2.0 / alpha));
        const float half_n = static_cast<float>(0.5 * static_cast<double>(nb));
        FlatMap<int32_t> best(alive.size());
        for (int32_t r : alive) {
            bool inserted;
            int32_t& b = best.find_or_insert(direction_bin(&unit[3 * r], nb, half_n), r, inserted);
            // the longest ray of the bin, the lowest cell key among equally long ones
            if (!inserted && (len[r] > len[b] || (len[r] == len[b] && tie[r] < tie[b]))) b = r;
        }
        if (2 * best.size() > alive.size()) break;
        best.for_each(
            [&](int64_t, int32_t r) { segs.push_back({r, inner, std::min(len[r], outer)}); });
        inner = outer;
        outer = 2.0f * outer;
        cur.swap(alive);
    }
    for (int32_t r : cur)
        if (len[r] > inner) segs.push_back({r, inner, len[r]});
    return segs;
}

// The box cell of return i: floor(p / res) in float64 (OctoMap's key) minus the box corner.
inline void return_cell(const CastInput& in, int64_t i, const double low[3], int64_t c[3]) {
    for (int a = 0; a < 3; ++a)
        c[a] = static_cast<int64_t>(std::floor(in.ends[3 * i + a] * in.inv)) -
               static_cast<int64_t>(low[a]);
}

// Flag the 26 neighbours of every hit cell kNearHit: this scan saw a surface there, so none
// of its rays may call them seen through (DUFOMap's allowance for localisation error).
template <class Flags>
void mark_near_hits(const int64_t dims[3], Flags& flags, const std::vector<Coord>& hits, int R) {
    const BoxIndex at(dims);
    for (const Coord& c : hits)
        for (int dx = -1; dx <= 1; ++dx)
            for (int dy = -1; dy <= 1; ++dy)
                for (int dz = -1; dz <= 1; ++dz)
                    flags[at(c.x + dx, c.y + dy, c.z + dz)] |= kNearHit;
}

template <class Flags>
void mark_cells(const CastInput& in, const double low[3], const int64_t dims[3], Flags& flags,
                std::vector<Coord>& free, std::vector<Coord>& hits, std::vector<Coord>& voids) {
    const BoxIndex at(dims);
    // Returns, keyed as OccupancyGrid.keys_of: never free; non-truncated ones are hits.
    for (int64_t i = 0; i < in.n; ++i) {
        int64_t c[3];
        return_cell(in, i, low, c);
        uint8_t& f = flags[at(c[0], c[1], c[2])];
        if (!in.far[i] && !(f & kHit)) {
            f |= kHit;
            hits.push_back({static_cast<int32_t>(c[0]), static_cast<int32_t>(c[1]),
                            static_cast<int32_t>(c[2])});
        }
        f |= kEndpoint;
    }
    mark_near_hits(dims, flags, hits, in.near_hit);

    // Rays, in float32 relative to the box corner: t = t0 + k * step, min(t, t1), unit * t + lo,
    // truncated (= floor: the box has a one-cell margin, so every sample is positive).
    std::vector<int32_t> rays;
    std::vector<int64_t> tie;
    select_rays(in, rays, tie);
    const size_t nr = rays.size();
    float lo[3];
    for (int a = 0; a < 3; ++a) lo[a] = static_cast<float>(in.origin[a] * in.inv - low[a]);
    std::vector<float> unit(3 * nr), len(nr);
    for (size_t r = 0; r < nr; ++r) {
        const int64_t i = rays[r];
        const float l = in.length[i];
        const float d = std::max(l, 1e-6f);
        for (int a = 0; a < 3; ++a) {
            const float de =
                static_cast<float>(in.ends[3 * i + a] * in.inv - in.origin[a] * in.inv);
            unit[3 * r + a] = de / d;
        }
        len[r] = l;
    }
    const std::vector<Segment> segs = segments(unit, len, tie);
    const float step = in.step;
    const uint32_t d0 = static_cast<uint32_t>(dims[0]), d1 = static_cast<uint32_t>(dims[1]),
                   d2 = static_cast<uint32_t>(dims[2]);
    size_t count = 0;
    constexpr uint8_t kNotVoid = kEndpoint | kNearHit | kVoid;
    for (const Segment& s : segs) {
        const float ux = unit[3 * s.ray], uy = unit[3 * s.ray + 1], uz = unit[3 * s.ray + 2];
        const float void_end = len[s.ray] - std::max(in.void_margin, in.void_fraction * len[s.ray]);
        int64_t n = static_cast<int64_t>((s.t1 - s.t0) / step) + 2;
        // float32 rounding of (t1 - t0) / step could leave the last sample short of t1: cast on
        // to it.
        while (s.t0 + static_cast<float>(n - 1) * step < s.t1) ++n;
        if (free.size() < count + static_cast<size_t>(n))
            free.resize(std::max(2 * free.size(), count + static_cast<size_t>(n)));
        Coord* out = free.data();
        for (int64_t k = 0; k < n; ++k) {
            const float t = std::min(s.t0 + static_cast<float>(k) * step, s.t1);
            const int32_t x = static_cast<int32_t>(ux * t + lo[0]);
            const int32_t y = static_cast<int32_t>(uy * t + lo[1]);
            const int32_t z = static_cast<int32_t>(uz * t + lo[2]);
            if ((static_cast<uint32_t>(x) >= d0) | (static_cast<uint32_t>(y) >= d1) |
                (static_cast<uint32_t>(z) >= d2))
                continue;  // cannot happen (the box has a one-cell margin); keeps memory safe
            uint8_t& f = flags[at(x, y, z)];
            const uint8_t old = f;
            f = old | kFree;
            out[count] = {x, y, z};  // kept only when the cell is new and not a return's
            count += (old & (kEndpoint | kFree)) == 0;
            if (t <= void_end && !(old & kNotVoid)) {
                f |= kVoid;
                voids.push_back({x, y, z});
            }
        }
    }
    free.resize(count);
}

// Zero every flag mark_cells set: the returns' cells, the hit cells' neighbours and the free
// cells it listed (a ray flags a cell first as new, and lists it, unless a return lies there).
template <class Flags>
void clear_cells(const CastInput& in, const double low[3], const int64_t dims[3], Flags& flags,
                 const std::vector<Coord>& free, const std::vector<Coord>& hits) {
    const BoxIndex at(dims);
    for (int64_t i = 0; i < in.n; ++i) {
        int64_t c[3];
        return_cell(in, i, low, c);
        flags[at(c[0], c[1], c[2])] = 0;
    }
    const int R = in.near_hit;
    for (const Coord& c : hits)
        for (int dx = -R; dx <= R; ++dx)
            for (int dy = -R; dy <= R; ++dy)
                for (int dz = -R; dz <= R; ++dz) flags[at(c.x + dx, c.y + dy, c.z + dz)] = 0;
    for (const Coord& c : free) flags[at(c.x, c.y, c.z)] = 0;
}

// Packed block keys -> index into ScanCells::block_keys, over the scan box's blocks.
class BlockMemo {
public:
    BlockMemo(const int64_t base[3], const int64_t dims[3]) {
        for (int a = 0; a < 3; ++a) {
            b0_[a] = floor_shift(base[a]);
            nb_[a] = floor_shift(base[a] + dims[a] - 1) - b0_[a] + 1;
        }
        const int64_t total = nb_[0] * nb_[1] * nb_[2];
        if (total <= kDenseBoxBlocks) dense_.assign(static_cast<size_t>(total), -1);
    }

    // Index of the block, or -1 when it is new (then `set` it).
    int32_t& at(int64_t bx, int64_t by, int64_t bz) {
        if (!dense_.empty())
            return dense_[((bx - b0_[0]) * nb_[1] + (by - b0_[1])) * nb_[2] + (bz - b0_[2])];
        bool inserted;
        return sparse_.find_or_insert(pack3(bx, by, bz), -1, inserted);
    }

private:
    int64_t b0_[3], nb_[3];
    std::vector<int32_t> dense_;
    FlatMap<int32_t> sparse_{64};
};

bool has_block(const int64_t* bkeys, int64_t n, int64_t key) {
    const int64_t* p = std::lower_bound(bkeys, bkeys + n, key);
    return p != bkeys + n && *p == key;
}

void to_cells(const std::vector<Coord>& coords, const int64_t base[3], BlockMemo& memo,
              const CastInput& in, ScanCells& out, std::vector<Cell>& cells,
              std::vector<int64_t>& missing) {
    cells.reserve(coords.size());
    for (const Coord& c : coords) {
        const int64_t kx = c.x + base[0], ky = c.y + base[1], kz = c.z + base[2];
        const int64_t bx = kx >> kBlockBits, by = ky >> kBlockBits, bz = kz >> kBlockBits;
        int32_t& id = memo.at(bx, by, bz);
        if (id < 0) {
            id = static_cast<int32_t>(out.block_keys.size());
            const int64_t key = pack3(bx, by, bz);
            out.block_keys.push_back(key);
            if (!has_block(in.bkeys, in.nbkeys, key)) missing.push_back(key);
        }
        const int64_t local = (kx & kBlockMask) | ((ky & kBlockMask) << kBlockBits) |
                              ((kz & kBlockMask) << (2 * kBlockBits));
        cells.push_back({id, static_cast<uint16_t>(local)});
    }
    std::sort(missing.begin(), missing.end());
}

void cast_impl(const CastInput& in, ScanCells& out) {
    double q_o[3], mn[3], mx[3];
    for (int a = 0; a < 3; ++a) mn[a] = mx[a] = q_o[a] = in.origin[a] * in.inv;
    for (int64_t i = 0; i < in.n; ++i)
        for (int a = 0; a < 3; ++a) {
            const double q = in.ends[3 * i + a] * in.inv;
            mn[a] = std::min(mn[a], q);
            mx[a] = std::max(mx[a], q);
        }
    // OccupancyGrid.keys_of's range check, before any state changes.
    for (int a = 0; a < 3; ++a)
        if (!(std::floor(mn[a]) + kKeyOffset >= 0.0) ||
            !(std::floor(mx[a]) + kKeyOffset < 2.0 * kKeyOffset)) {
            out.in_range = false;
            return;
        }
    // one cell of margin for the rays, near_hit cells for the hits' neighbourhoods
    const double pad = std::max(1, in.near_hit);
    double low[3];
    int64_t dims[3], base[3];
    for (int a = 0; a < 3; ++a) {
        low[a] = std::floor(mn[a]) - pad;
        dims[a] = static_cast<int64_t>(std::floor(mx[a]) - low[a] + 1.0 + pad);
        base[a] = static_cast<int64_t>(low[a]) + kKeyOffset;
    }
    const int64_t n_box = dims[0] * dims[1] * dims[2];
    std::vector<Coord> free, hits, voids;
    if (n_box <= kDenseBoxCells) {
        DenseFlags flags(n_box);
        mark_cells(in, low, dims, flags, free, hits, voids);
        clear_cells(in, low, dims, flags, free, hits);
    } else {
        SparseFlags flags(static_cast<size_t>(8 * in.n));
        mark_cells(in, low, dims, flags, free, hits, voids);
    }
    BlockMemo memo(base, dims);
    to_cells(free, base, memo, in, out, out.free_cells, out.missing_free);
    to_cells(hits, base, memo, in, out, out.hit_cells, out.missing_hit);
    std::vector<int64_t> none;  // void cells are free cells: their blocks are listed already
    to_cells(voids, base, memo, in, out, out.void_cells, none);
}

template <class T>
using carray = py::array_t<T, py::array::c_style | py::array::forcecast>;

template <class T>
inline T dot3(const T* a) {
    return a[0] * a[0] + a[1] * a[1] + a[2] * a[2];
}

// OccupancyGrid.insert_scan's preparation of a raw cloud: drop non-finite rows, truncate rays
// longer than max_range (<= 0: none) to it, and the float32 ray lengths in cell units.
struct Prepared {
    std::vector<double> ends;
    std::vector<uint8_t> far;
    std::vector<float> length;
};

void prepare(const double* pts, int64_t n, const double o[3], double max_range, double inv,
             Prepared& out) {
    out.ends.reserve(3 * n);
    out.far.reserve(n);
    out.length.reserve(n);
    for (int64_t i = 0; i < n; ++i) {
        const double* p = pts + 3 * i;
        if (!(std::isfinite(p[0]) && std::isfinite(p[1]) && std::isfinite(p[2]))) continue;
        double e[3] = {p[0], p[1], p[2]};
        bool far = false;
        if (max_range > 0) {
            const double d[3] = {p[0] - o[0], p[1] - o[1], p[2] - o[2]};
            const double rng = std::sqrt(dot3(d));
            far = rng > max_range;
            if (far) {
                const double scale = max_range / rng;
                for (int a = 0; a < 3; ++a) e[a] = o[a] + d[a] * scale;
            }
        }
        float de[3];
        for (int a = 0; a < 3; ++a) {
            out.ends.push_back(e[a]);
            de[a] = static_cast<float>(e[a] * inv - o[a] * inv);
        }
        out.far.push_back(far);
        out.length.push_back(std::sqrt(dot3(de)));
    }
}

ScanCells cast(CastInput& in) {
    ScanCells out;
    out.num_points = in.n;
    if (in.n > 0) cast_impl(in, out);
    return out;
}

ScanCells cast_points(const carray<double>& points, const carray<double>& origin, double max_range,
                      double inv, double free_ray_voxel, float step, const carray<int64_t>& bkeys,
                      float void_margin, float void_fraction, int near_hit) {
    if (points.ndim() != 2 || points.shape(1) != 3) throw std::invalid_argument("points: (N, 3)");
    if (origin.size() != 3) throw std::invalid_argument("origin must hold 3 values");
    if (points.shape(0) >= std::numeric_limits<int32_t>::max())
        throw std::invalid_argument("too many points");
    double o[3];
    for (int a = 0; a < 3; ++a) o[a] = origin.data()[a];
    const double* pts = points.data();
    const int64_t n = points.shape(0);
    const int64_t* keys = bkeys.data();
    const int64_t nkeys = bkeys.size();
    py::gil_scoped_release release;
    Prepared prep;
    prepare(pts, n, o, max_range, inv, prep);
    CastInput in{prep.ends.data(),
                 prep.far.data(),
                 prep.length.data(),
                 static_cast<int64_t>(prep.far.size()),
                 {o[0], o[1], o[2]},
                 inv,
                 free_ray_voxel,
                 step,
                 keys,
                 nkeys,
                 void_margin,
                 void_fraction,
                 near_hit};
    return cast(in);
}

// A pool array written in place (no forcecast copy): writeable, C-contiguous, (M, 4096) of T.
template <class T>
T* pool_data(const py::array& obj, int64_t rows, const char* what) {
    if (!obj.dtype().is(py::dtype::of<T>()) || obj.ndim() != 2 || obj.shape(1) != kBlockCells ||
        !(obj.flags() & py::array::c_style) || !obj.writeable() || obj.shape(0) < rows)
        throw std::invalid_argument(std::string(what) +
                                    " must be a writeable C-contiguous (M, 4096) pool");
    return static_cast<T*>(const_cast<void*>(obj.data()));
}

// Count one more scan in each listed cell's evidence (saturating at 65535).
void count_cells(const std::vector<Cell>& list, const std::vector<int64_t>& block_slot,
                 uint16_t* pool) {
    for (const Cell& c : list) {
        uint16_t& v = pool[block_slot[c.block] * kBlockCells + c.local];
        v = static_cast<uint16_t>(v + (v < 65535));
    }
}

void apply_scan(ScanCells& scan, py::array pool_obj, const carray<int64_t>& bkeys,
                const carray<int64_t>& bslot, double l_miss, double l_hit, double l_min,
                double l_max, py::object void_obj, py::object hits_obj) {
    // The pool is written in place: no forcecast copy.
    auto pool = py::array_t<float>::ensure(pool_obj);
    if (!pool || !pool_obj.dtype().is(py::dtype::of<float>()) || pool.ndim() != 2 ||
        pool.shape(1) != kBlockCells || !(pool.flags() & py::array::c_style) || !pool.writeable())
        throw std::invalid_argument(
            "pool must be a writeable C-contiguous float32 (M, 4096) array");
    uint16_t* void_pool = void_obj.is_none() ? nullptr
                                             : pool_data<uint16_t>(void_obj.cast<py::array>(),
                                                                   pool.shape(0), "void pool");
    uint16_t* hits_pool = hits_obj.is_none() ? nullptr
                                             : pool_data<uint16_t>(hits_obj.cast<py::array>(),
                                                                   pool.shape(0), "hit pool");
    if (scan.applied) throw std::invalid_argument("scan cells already applied");
    if (!scan.in_range) throw std::invalid_argument("scan was out of the key range");
    if (bkeys.size() != bslot.size()) throw std::invalid_argument("bkeys and bslot differ in size");
    float* cells = pool.mutable_data();
    const int64_t rows = pool.shape(0);
    const int64_t* keys = bkeys.data();
    const int64_t* slots = bslot.data();
    const int64_t nkeys = bkeys.size();
    bool ok = true;
    {
        py::gil_scoped_release release;
        std::vector<float*> block(scan.block_keys.size());
        std::vector<int64_t> block_slot(scan.block_keys.size());
        for (size_t b = 0; b < block.size() && ok; ++b) {
            const int64_t* p = std::lower_bound(keys, keys + nkeys, scan.block_keys[b]);
            ok = p != keys + nkeys && *p == scan.block_keys[b] && slots[p - keys] >= 0 &&
                 slots[p - keys] < rows;
            if (ok) {
                block_slot[b] = slots[p - keys];
                block[b] = cells + block_slot[b] * kBlockCells;
            }
        }
        // clip(nan_to_num(old) + delta, l_min, l_max) in float32, once per cell.
        auto update = [&](const std::vector<Cell>& list, float delta) {
            const float lo = static_cast<float>(l_min), hi = static_cast<float>(l_max);
            for (const Cell& c : list) {
                float& v = block[c.block][c.local];
                const float old = std::isnan(v) ? 0.0f : v;
                v = std::min(std::max(old + delta, lo), hi);
            }
        };
        if (ok) {
            update(scan.free_cells, static_cast<float>(l_miss));
            update(scan.hit_cells, static_cast<float>(l_hit));
            if (void_pool) count_cells(scan.void_cells, block_slot, void_pool);
            if (hits_pool) count_cells(scan.hit_cells, block_slot, hits_pool);
        }
    }
    if (!ok) throw std::invalid_argument("a block of the scan is missing from the pool");
    scan.applied = true;
}

py::array_t<int64_t> to_array(const std::vector<int64_t>& v) {
    py::array_t<int64_t> a(static_cast<py::ssize_t>(v.size()));
    std::copy(v.begin(), v.end(), a.mutable_data());
    return a;
}

py::array_t<int64_t> cell_keys(const ScanCells& s, const std::vector<Cell>& list) {
    py::array_t<int64_t> a({static_cast<py::ssize_t>(list.size()), py::ssize_t(3)});
    int64_t* p = a.mutable_data();
    for (const Cell& c : list) {
        const int64_t b = s.block_keys[c.block];
        const int64_t bx = b >> 32, by = (b >> 16) & 0xFFFF, bz = b & 0xFFFF;
        *p++ = (bx << kBlockBits) | (c.local & kBlockMask);
        *p++ = (by << kBlockBits) | ((c.local >> kBlockBits) & kBlockMask);
        *p++ = (bz << kBlockBits) | (c.local >> (2 * kBlockBits));
    }
    return a;
}

// ------------------------------------------------------------------ dynamic cells
// DUFOMap's rule (Duberg et al., RA-L 2024): space a ray saw through is empty, so whatever
// lies there at another time is not part of the site. A cell is *seen through* when at least
// `min_void` scans saw through it and at least `ratio` times as many as hit it; it is
// *dynamic* when, in addition, neither it nor any of its 26 neighbours is a *surface*: a
// cell hit more than `guard` times as often as seen through, plus `floor`. DUFOMap's "ever
// seen empty" alone would condemn the tangent cells of a pillar or a noisy wall, which rays
// graze where their scan had no return; those border the surface's own cells, while a
// walker's cells border air and each other. A second pass (join_bodies) adds the cells of a
// body that no later ray crossed.

// The pool slots of a block's 27 neighbour blocks (-1: absent), from the sorted block table.
std::vector<int64_t> neighbour_slots(const int64_t* bkeys, const int64_t* bslot, int64_t nkeys,
                                     int64_t bkey) {
    const int64_t bx = bkey >> 32, by = (bkey >> 16) & 0xFFFF, bz = bkey & 0xFFFF;
    std::vector<int64_t> out(27, -1);
    for (int dx = -1; dx <= 1; ++dx)
        for (int dy = -1; dy <= 1; ++dy)
            for (int dz = -1; dz <= 1; ++dz) {
                const int64_t x = bx + dx, y = by + dy, z = bz + dz;
                if (x < 0 || y < 0 || z < 0 || x > 0xFFF || y > 0xFFF || z > 0xFFF) continue;
                const int64_t key = pack3(x, y, z);
                const int64_t* p = std::lower_bound(bkeys, bkeys + nkeys, key);
                if (p != bkeys + nkeys && *p == key)
                    out[(dx + 1) * 9 + (dy + 1) * 3 + (dz + 1)] = bslot[p - bkeys];
            }
    return out;
}

struct Evidence {
    const uint16_t* voids;
    const uint16_t* hits;
    uint16_t min_void;
    double ratio, guard, floor;

    bool seen_through(int64_t j) const {
        return voids[j] >= min_void && voids[j] >= ratio * hits[j];
    }
    bool surface(int64_t j) const { return hits[j] > guard * voids[j] + floor; }
};

// Calls f(index) with the pool index of each of the 26 neighbours of cell (x, y, z) of a
// block (its neighbour blocks' slots `nb`; and of the cell itself with `self`) that lies in
// a block the grid has; f returning true stops the walk.
template <class F>
void for_neighbours(const std::vector<int64_t>& nb, int64_t x, int64_t y, int64_t z, bool self,
                    F f) {
    for (int dx = -1; dx <= 1; ++dx)
        for (int dy = -1; dy <= 1; ++dy)
            for (int dz = -1; dz <= 1; ++dz) {
                if (!self && !dx && !dy && !dz) continue;
                const int64_t nx = x + dx, ny = y + dy, nz = z + dz;
                const int ox = nx < 0 ? 0 : (nx > kBlockMask ? 2 : 1);
                const int oy = ny < 0 ? 0 : (ny > kBlockMask ? 2 : 1);
                const int oz = nz < 0 ? 0 : (nz > kBlockMask ? 2 : 1);
                const int64_t slot = nb[ox * 9 + oy * 3 + oz];
                if (slot < 0) continue;
                const int64_t local = (nx & kBlockMask) | ((ny & kBlockMask) << kBlockBits) |
                                      ((nz & kBlockMask) << (2 * kBlockBits));
                if (f(slot * kBlockCells + local)) return;
            }
}

// Whether a cell or a neighbour is a surface; cells of absent blocks are unknown, not surfaces.
bool borders_surface(const Evidence& ev, const std::vector<int64_t>& nb, int64_t x, int64_t y,
                     int64_t z) {
    bool found = false;
    for_neighbours(nb, x, y, z, true, [&](int64_t j) { return found = ev.surface(j); });
    return found;
}

// The second pass: a cell hit but no surface, most of whose hit neighbours (at least two) are
// dynamic, is part of the same moving body: a walker's cell no later ray happened to cross
// (a body's far side, the cells where it stood at the end of a walk) borders its own
// seen-through cells, while a static cell beside a stray return borders its surface.
void join_bodies(const Evidence& ev, const int64_t* keys, const int64_t* slots, int64_t nkeys,
                 const int64_t* sb, int64_t nblocks, uint8_t* flags) {
    const std::vector<uint8_t> first(flags, flags + nblocks * kBlockCells);
    for (int64_t b = 0; b < nblocks; ++b) {
        const int64_t base = b * kBlockCells;
        std::vector<int64_t> nb;
        for (int64_t i = 0; i < kBlockCells; ++i) {
            const int64_t j = base + i;
            if (first[j] || ev.hits[j] == 0 || ev.surface(j)) continue;
            if (nb.empty()) nb = neighbour_slots(keys, slots, nkeys, sb[b]);
            int hit = 0, dynamic = 0;
            for_neighbours(nb, i & kBlockMask, (i >> kBlockBits) & kBlockMask,
                           i >> (2 * kBlockBits), false, [&](int64_t q) {
                               if (ev.hits[q] > 0) hit += 1, dynamic += first[q];
                               return false;
                           });
            if (dynamic >= 2 && 2 * dynamic > hit) flags[j] = 1;
        }
    }
}

py::array_t<uint8_t> classify_cells(const carray<uint16_t>& void_pool,
                                    const carray<uint16_t>& hit_pool, const carray<int64_t>& bkeys,
                                    const carray<int64_t>& bslot, const carray<int64_t>& slot_bkey,
                                    int64_t nblocks, int64_t min_void, double ratio, double guard,
                                    double floor) {
    if (void_pool.ndim() != 2 || void_pool.shape(1) != kBlockCells || hit_pool.ndim() != 2 ||
        hit_pool.shape(1) != kBlockCells || void_pool.shape(0) < nblocks ||
        hit_pool.shape(0) < nblocks || slot_bkey.size() < nblocks || bkeys.size() != bslot.size())
        throw std::invalid_argument("classify_cells: pools and block tables do not match");
    py::array_t<uint8_t> out({static_cast<py::ssize_t>(nblocks), py::ssize_t(kBlockCells)});
    uint8_t* flags = out.mutable_data();
    const Evidence ev{void_pool.data(),
                      hit_pool.data(),
                      static_cast<uint16_t>(std::clamp<int64_t>(min_void, 1, 65535)),
                      ratio,
                      guard,
                      floor};
    const int64_t* keys = bkeys.data();
    const int64_t* slots = bslot.data();
    const int64_t* sb = slot_bkey.data();
    const int64_t nkeys = bkeys.size();
    py::gil_scoped_release release;
    std::fill(flags, flags + nblocks * kBlockCells, uint8_t(0));
    for (int64_t b = 0; b < nblocks; ++b) {
        const int64_t base = b * kBlockCells;
        bool any = false;
        for (int64_t i = 0; i < kBlockCells && !any; ++i) any = ev.seen_through(base + i);
        if (!any) continue;
        const std::vector<int64_t> nb = neighbour_slots(keys, slots, nkeys, sb[b]);
        for (int64_t i = 0; i < kBlockCells; ++i) {
            if (!ev.seen_through(base + i)) continue;
            const int64_t x = i & kBlockMask, y = (i >> kBlockBits) & kBlockMask,
                          z = i >> (2 * kBlockBits);
            flags[base + i] = borders_surface(ev, nb, x, y, z) ? 0 : 1;
        }
    }
    join_bodies(ev, keys, slots, nkeys, sb, nblocks, flags);
    return out;
}

// One point of the final pass's tiles (survey/tiles.py's TILE_RECORD).
struct TileRecord {
    float x, y, z, dt, i;
    uint32_t scan;
};
static_assert(sizeof(TileRecord) == 24, "survey/tiles.py's TILE_RECORD");

// The value of each point's cell in a uint8 cell pool (0 where the grid has no block);
// `point(i, xyz)` gives the i-th point. Called without the GIL.
template <class Point>
void lookup_into(int64_t n, const Point& point, double inv, const carray<uint8_t>& pool,
                 const carray<int64_t>& bkeys, const carray<int64_t>& bslot, uint8_t* o) {
    const uint8_t* cells = pool.data();
    const int64_t* keys = bkeys.data();
    const int64_t* slots = bslot.data();
    const int64_t nkeys = bkeys.size(), rows = pool.shape(0);
    int64_t last_key = std::numeric_limits<int64_t>::min(), last_slot = -1;
    for (int64_t i = 0; i < n; ++i) {
        double p[3];
        point(i, p);
        int64_t k[3];
        bool ok = true;
        for (int a = 0; a < 3; ++a) {
            const double q = std::floor(p[a] * inv) + kKeyOffset;
            ok = ok && q >= 0.0 && q < 2.0 * kKeyOffset;
            k[a] = ok ? static_cast<int64_t>(q) : 0;
        }
        o[i] = 0;
        if (!ok) continue;
        const int64_t bkey = pack3(k[0] >> kBlockBits, k[1] >> kBlockBits, k[2] >> kBlockBits);
        if (bkey != last_key) {  // consecutive points of a scan share blocks
            const int64_t* f = std::lower_bound(keys, keys + nkeys, bkey);
            last_key = bkey;
            last_slot = (f != keys + nkeys && *f == bkey) ? slots[f - keys] : -1;
        }
        if (last_slot < 0 || last_slot >= rows) continue;
        const int64_t local = (k[0] & kBlockMask) | ((k[1] & kBlockMask) << kBlockBits) |
                              ((k[2] & kBlockMask) << (2 * kBlockBits));
        o[i] = cells[last_slot * kBlockCells + local];
    }
}

void check_pool(const carray<uint8_t>& pool, const carray<int64_t>& bkeys,
                const carray<int64_t>& bslot) {
    if (pool.ndim() != 2 || pool.shape(1) != kBlockCells || bkeys.size() != bslot.size())
        throw std::invalid_argument("lookup_cells: pool and block tables do not match");
}

// The value of each point's cell in a uint8 cell pool (0 where the grid has no block).
py::array_t<uint8_t> lookup_cells(const carray<double>& points, double inv,
                                  const carray<uint8_t>& pool, const carray<int64_t>& bkeys,
                                  const carray<int64_t>& bslot) {
    if (points.ndim() != 2 || points.shape(1) != 3) throw std::invalid_argument("points: (N, 3)");
    check_pool(pool, bkeys, bslot);
    const int64_t n = points.shape(0);
    py::array_t<uint8_t> out(n);
    const double* p = points.data();
    {
        py::gil_scoped_release release;
        lookup_into(
            n, [&](int64_t i, double q[3]) { std::copy(p + 3 * i, p + 3 * i + 3, q); }, inv, pool,
            bkeys, bslot, out.mutable_data());
    }
    return out;
}

// The same for the final pass's tile records (TileRecord rows (M, 6): float32 offsets from
// `origin`), each point rebuilt as survey/tiles.py does (float64 offset + origin): the
// dynamic cells of a tile's returns without a float64 copy of the tile.
py::array_t<uint8_t> lookup_records(const carray<uint32_t>& rows, const carray<double>& origin,
                                    double inv, const carray<uint8_t>& pool,
                                    const carray<int64_t>& bkeys, const carray<int64_t>& bslot) {
    if (rows.ndim() != 2 || rows.shape(1) != 6 || origin.size() != 3)
        throw std::invalid_argument("lookup_records: rows (M, 6), origin (3,)");
    check_pool(pool, bkeys, bslot);
    const int64_t m = rows.shape(0);
    py::array_t<uint8_t> out(m);
    const auto* r = reinterpret_cast<const TileRecord*>(rows.data());
    const double o[3] = {origin.data()[0], origin.data()[1], origin.data()[2]};
    {
        py::gil_scoped_release release;
        lookup_into(
            m,
            [&](int64_t i, double q[3]) {
                q[0] = double(r[i].x) + o[0], q[1] = double(r[i].y) + o[1],
                q[2] = double(r[i].z) + o[2];
            },
            inv, pool, bkeys, bslot, out.mutable_data());
    }
    return out;
}

// ------------------------------------------------------------------ survey voxels
// The survey cloud's voxels: every point of every scan (at its final pose) goes into the
// voxel of `voxel` metres holding it; a voxel keeps the sums for its mean position and
// intensity, its first point's time and scan, its point count and how many scans hit it
// (the noise test: a return no other scan confirms stands alone in its voxel). Memory grows
// with the surface seen, not with the flight: a revisited voxel costs nothing more.

constexpr int kVoxelBits = 21;  // per axis: ±2^20 voxels (±52 km at 5 cm)

// Eigenvalues (ascending) and the eigenvector of the smallest of a symmetric 3×3 matrix,
// by cyclic Jacobi rotations (a few sweeps reach double precision for 3×3).
void smallest_eigen(double a[3][3], double lam[3], double vec[3]) {
    double v[3][3] = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
    for (int sweep = 0; sweep < 12; ++sweep) {
        const double off = a[0][1] * a[0][1] + a[0][2] * a[0][2] + a[1][2] * a[1][2];
        if (off < 1e-30) break;
        for (int p = 0; p < 2; ++p)
            for (int q = p + 1; q < 3; ++q) {
                if (std::fabs(a[p][q]) < 1e-300) continue;
                const double theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
                const double t =
                    (theta >= 0 ? 1.0 : -1.0) / (std::fabs(theta) + std::sqrt(theta * theta + 1.0));
                const double c = 1.0 / std::sqrt(t * t + 1.0), s = t * c;
                for (int k = 0; k < 3; ++k) {  // A <- A J (columns p, q)
                    const double akp = a[k][p], akq = a[k][q];
                    a[k][p] = c * akp - s * akq;
                    a[k][q] = s * akp + c * akq;
                }
                for (int k = 0; k < 3; ++k) {  // A <- J^T A (rows p, q)
                    const double apk = a[p][k], aqk = a[q][k];
                    a[p][k] = c * apk - s * aqk;
                    a[q][k] = s * apk + c * aqk;
                }
                for (int k = 0; k < 3; ++k) {
                    const double vkp = v[k][p], vkq = v[k][q];
                    v[k][p] = c * vkp - s * vkq;
                    v[k][q] = s * vkp + c * vkq;
                }
            }
    }
    int order[3] = {0, 1, 2};
    std::sort(order, order + 3, [&](int i, int j) { return a[i][i] < a[j][j]; });
    for (int i = 0; i < 3; ++i) lam[i] = a[order[i]][order[i]];
    for (int k = 0; k < 3; ++k) vec[k] = v[k][order[0]];
}
constexpr int64_t kVoxelHalf = int64_t(1) << (kVoxelBits - 1);

struct VoxelSums {
    double sx, sy, sz;  // sums of the points' offsets from the voxel's corner
    double si;          // sum of intensity
    double t_first;
    int32_t scan_first, last_scan, count, scans;
    int32_t excluded;  // set by exclude(): a dynamic voxel, in no output and no neighbourhood
};

class VoxelCloud {
public:
    explicit VoxelCloud(double voxel) : voxel_(voxel), inv_(1.0 / voxel) {
        if (!(voxel > 0)) throw std::invalid_argument("voxel must be positive");
    }

    // Points (N, 3) with intensity and time; rows where `skip` is nonzero are left out.
    // float32 points (the estimator's world points, as they come during mapping) or float64.
    void add(const py::array& pts, const carray<float>& inten, const carray<double>& times,
             int64_t scan, const std::optional<carray<uint8_t>>& skip) {
        if (py::isinstance<py::array_t<float>>(pts))
            add_rows(py::array_t<float, py::array::c_style | py::array::forcecast>(pts), inten,
                     times, scan, skip);
        else
            add_rows(carray<double>(pts), inten, times, scan, skip);
    }

    // Points with a scan index each (the final pass's tiles: runs of several scans, each
    // scan's points consecutive, so the scans per voxel are counted as in add()).
    void add_scans(const carray<double>& pts, const carray<float>& inten,
                   const carray<double>& times, const carray<int32_t>& scans) {
        if (scans.size() != (pts.ndim() == 2 ? pts.shape(0) : -1))
            throw std::invalid_argument("VoxelCloud.add_scans: one scan index per point");
        add_rows(pts, inten, times, 0, std::nullopt, scans.data());
    }

    // The final pass's tile records (TileRecord rows: float32 offsets from `origin`, time
    // after the scan's end, intensity, scan) with each scan's end time in `stamps`: the
    // points rebuilt as survey/tiles.py does (float64 offset + origin), no numpy copies.
    void add_records(const carray<uint32_t>& rows, const carray<double>& origin,
                     const carray<double>& stamps, const std::optional<carray<uint8_t>>& skip) {
        if (rows.ndim() != 2 || rows.shape(1) != 6 || origin.size() != 3)
            throw std::invalid_argument("VoxelCloud.add_records: rows (M, 6), origin (3,)");
        const int64_t m = rows.shape(0);
        const auto* r = reinterpret_cast<const TileRecord*>(rows.data());
        const double* o = origin.data();
        const double* st = stamps.data();
        carray<double> pts({static_cast<py::ssize_t>(m), py::ssize_t(3)}), times(m);
        carray<float> inten(m);
        std::vector<int32_t> scans(static_cast<size_t>(m));
        double* P = pts.mutable_data();
        double* T = times.mutable_data();
        float* I = inten.mutable_data();
        int32_t* S = scans.data();
        for (int64_t i = 0; i < m; ++i) {
            if (r[i].scan >= static_cast<uint64_t>(stamps.size()))
                throw std::invalid_argument("VoxelCloud.add_records: scan without a stamp");
            P[3 * i] = double(r[i].x) + o[0];
            P[3 * i + 1] = double(r[i].y) + o[1];
            P[3 * i + 2] = double(r[i].z) + o[2];
            T[i] = st[r[i].scan] + double(r[i].dt);
            I[i] = r[i].i;
            S[i] = static_cast<int32_t>(r[i].scan);
        }
        add_rows(pts, inten, times, 0, skip, S);
    }

    // The noise test at `cell` (a multiple of the voxel, aligned to it) without a second
    // cloud: 1 for each voxel whose cell at least two scans hit, centres() order. Exact from
    // the voxels alone: a cell is hit by two scans when one of its voxels is, or when two of
    // its voxels were each hit by one scan but not the same one.
    py::array_t<uint8_t> confirmed_by_two(double cell) const {
        struct Seen {
            int32_t scan;
            uint8_t two;
        };
        py::array_t<uint8_t> out(static_cast<py::ssize_t>(sums_.size()));
        uint8_t* o = out.mutable_data();
        {
            py::gil_scoped_release release;  // the final pass's tiles run on two threads
            const double inv = 1.0 / cell;
            FlatMap<int32_t> index(sums_.size());
            std::vector<Seen> cells;
            std::vector<int32_t> of(sums_.size(), -1);
            for (size_t i = 0; i < sums_.size(); ++i) {
                const VoxelSums& v = sums_[i];
                if (v.excluded) continue;
                int64_t k[3];
                for (int a = 0; a < 3; ++a)
                    k[a] = static_cast<int64_t>(
                        std::floor((corners_[3 * i + a] + 0.5 * voxel_) * inv));
                bool inserted;
                int32_t& c = index.find_or_insert(pack_voxel(k), -1, inserted);
                if (inserted) {
                    c = static_cast<int32_t>(cells.size());
                    cells.push_back({v.last_scan, static_cast<uint8_t>(v.scans >= 2)});
                } else if (v.scans >= 2 || v.last_scan != cells[static_cast<size_t>(c)].scan) {
                    cells[static_cast<size_t>(c)].two = 1;
                }
                of[i] = c;
            }
            for (size_t i = 0; i < sums_.size(); ++i)
                o[i] = of[i] >= 0 ? cells[static_cast<size_t>(of[i])].two : 0;
        }
        return out;
    }

    // Points per voxel, centres() order.
    py::array_t<int32_t> counts() const {
        py::array_t<int32_t> out(static_cast<py::ssize_t>(sums_.size()));
        int32_t* o = out.mutable_data();
        for (size_t i = 0; i < sums_.size(); ++i) o[i] = sums_[i].count;
        return out;
    }

    // The centre of every voxel, in the order they were first hit (for the grid's flags).
    py::array_t<double> centres() const {
        py::array_t<double> out({static_cast<py::ssize_t>(sums_.size()), py::ssize_t(3)});
        double* o = out.mutable_data();
        for (size_t i = 0; i < 3 * sums_.size(); ++i) o[i] = corners_[i] + 0.5 * voxel_;
        return out;
    }

    // Leave out the voxels whose `mask` (one per voxel, centres() order) is nonzero: in no
    // output, no count and no smoothing neighbourhood. Returns the points they held.
    int64_t exclude(const carray<uint8_t>& mask) {
        if (static_cast<size_t>(mask.size()) != sums_.size())
            throw std::invalid_argument("VoxelCloud.exclude: one flag per voxel");
        const uint8_t* m = mask.data();
        int64_t n = 0;
        for (size_t i = 0; i < sums_.size(); ++i)
            if (m[i] && !sums_[i].excluded) sums_[i].excluded = 1, n += sums_[i].count;
        return n;
    }

private:
    template <class T>
    void add_rows(const py::array_t<T, py::array::c_style | py::array::forcecast>& pts,
                  const carray<float>& inten, const carray<double>& times, int64_t scan,
                  const std::optional<carray<uint8_t>>& skip, const int32_t* per_point = nullptr) {
        const int64_t n = pts.ndim() == 2 ? pts.shape(0) : -1;
        if (pts.ndim() != 2 || pts.shape(1) != 3 || inten.size() != n || times.size() != n ||
            (skip && skip->size() != n))
            throw std::invalid_argument("VoxelCloud.add: fields of different lengths");
        if (scan < 0 || scan > std::numeric_limits<int32_t>::max())
            throw std::invalid_argument("VoxelCloud.add: scan index out of range");
        const T* p = pts.data();
        const float* it = inten.data();
        const double* t = times.data();
        const uint8_t* sk = skip ? skip->data() : nullptr;
        if (per_point)
            for (int64_t i = 0; i < n; ++i)
                if (per_point[i] < 0)
                    throw std::invalid_argument("VoxelCloud: negative scan index");
        bool in_range = true;
        {
            py::gil_scoped_release release;
            const int32_t s0 = static_cast<int32_t>(scan);
            // The voxel keys first, then the sums with the hash slots prefetched kAhead points
            // ahead (and the sums of voxels already there half as far): the table outgrows the
            // caches on a large site, and a return's look-up is otherwise a miss or two.
            std::vector<int64_t> keys(static_cast<size_t>(n), kNoVoxel);
            std::vector<double> offs(3 * static_cast<size_t>(n));
            for (int64_t i = 0; i < n; ++i) {
                if (sk && sk[i]) continue;
                int64_t k[3];
                const double q[3] = {double(p[3 * i]), double(p[3 * i + 1]), double(p[3 * i + 2])};
                if (cell_of(q, k, &offs[3 * i]))
                    keys[i] = pack_voxel(k);
                else
                    in_range = false;
            }
            constexpr int64_t kAhead = 16;
            int64_t last_key = kNoVoxel;
            int32_t last_idx = -1;
            for (int64_t i = 0; i < n; ++i) {
                if (i + kAhead < n && keys[i + kAhead] != kNoVoxel)
                    index_.prefetch(keys[i + kAhead]);
                if (i + kAhead / 2 < n && keys[i + kAhead / 2] != kNoVoxel) {
                    const int32_t* ahead = index_.find(keys[i + kAhead / 2]);
                    if (ahead) prefetch_sums(*ahead);
                }
                const int64_t key = keys[i];
                if (key == kNoVoxel) continue;
                const int32_t s = per_point ? per_point[i] : s0;
                if (key != last_key) {  // consecutive returns of a sweep often share a voxel
                    bool inserted;
                    int32_t& idx = index_.find_or_insert(key, -1, inserted);
                    if (inserted) {
                        idx = static_cast<int32_t>(sums_.size());
                        sums_.push_back({0, 0, 0, 0, t[i], s, -1, 0, 0, 0});
                        for (int a = 0; a < 3; ++a)
                            corners_.push_back(static_cast<double>(unpack_axis(key, a)) * voxel_);
                    }
                    last_key = key, last_idx = idx;
                }
                const double* off = &offs[3 * i];
                VoxelSums& v = sums_[static_cast<size_t>(last_idx)];
                v.sx += off[0], v.sy += off[1], v.sz += off[2], v.si += it[i];
                if (t[i] < v.t_first) v.t_first = t[i], v.scan_first = s;
                v.count += 1;
                if (v.last_scan != s) v.last_scan = s, v.scans += 1;
            }
        }
        if (!in_range) throw std::invalid_argument("a point lies beyond the survey voxels' range");
    }

public:
    // How many scans hit the voxel of each point (0: none, or a left-out voxel).
    py::array_t<int32_t> scans_at(const carray<double>& pts) const {
        if (pts.ndim() != 2 || pts.shape(1) != 3) throw std::invalid_argument("points: (N, 3)");
        const int64_t n = pts.shape(0);
        py::array_t<int32_t> out(n);
        int32_t* o = out.mutable_data();
        const double* p = pts.data();
        for (int64_t i = 0; i < n; ++i) {
            int64_t k[3];
            double off[3];
            const int32_t* idx = cell_of(p + 3 * i, k, off) ? index_.find(pack_voxel(k)) : nullptr;
            const VoxelSums* v = idx ? &sums_[static_cast<size_t>(*idx)] : nullptr;
            o[i] = v && !v->excluded ? v->scans : 0;
        }
        return out;
    }

    // Mean position (float64), mean intensity, first time and scan, point and scan counts of
    // every voxel hit by at least `min_scans` scans, in the order the voxels were first hit.
    py::tuple voxels(int64_t min_scans, double flatness) const {
        size_t k = 0;
        for (const VoxelSums& v : sums_) k += kept(v, min_scans);
        const auto K = static_cast<py::ssize_t>(k);
        py::array_t<double> xyz({K, py::ssize_t(3)}), time(K);
        py::array_t<float> inten(K);
        py::array_t<int32_t> scan(K), count(K), scans(K);
        double* X = xyz.mutable_data();
        double* T = time.mutable_data();
        float* I = inten.mutable_data();
        int32_t *S = scan.mutable_data(), *C = count.mutable_data(), *N = scans.mutable_data();
        {
            // without the GIL: the final pass smooths one tile while another is read
            py::gil_scoped_release release;
            const std::vector<double> smooth =
                flatness > 0 ? onto_planes(min_scans, flatness) : std::vector<double>();
            size_t j = 0;
            for (size_t i = 0; i < sums_.size(); ++i) {
                const VoxelSums& v = sums_[i];
                if (!kept(v, min_scans)) continue;
                const double c = v.count;
                if (flatness > 0)
                    std::copy(&smooth[3 * i], &smooth[3 * i] + 3, X + 3 * j);
                else
                    mean(i, X + 3 * j);
                I[j] = static_cast<float>(v.si / c);
                T[j] = v.t_first;
                S[j] = v.scan_first, C[j] = v.count, N[j] = v.scans;
                ++j;
            }
        }
        return py::make_tuple(xyz, inten, time, scan, count, scans);
    }

    // Points in voxels hit by fewer than `min_scans` scans (what the noise test removes).
    int64_t points_below(int64_t min_scans) const {
        int64_t n = 0;
        for (const VoxelSums& v : sums_) n += !v.excluded && v.scans < min_scans ? v.count : 0;
        return n;
    }

    size_t size() const { return sums_.size(); }
    // Bytes held: the voxel sums, their corners and the hash table's slots (load <= 1/2).
    size_t bytes() const {
        size_t slots = 16;
        while (slots < 2 * (sums_.size() + 1)) slots <<= 1;
        return sums_.capacity() * sizeof(VoxelSums) + corners_.capacity() * sizeof(double) +
               slots * 2 * sizeof(int64_t);
    }

private:
    static bool kept(const VoxelSums& v, int64_t min_scans) {
        return !v.excluded && v.scans >= min_scans;
    }

    void mean(size_t i, double out[3]) const {
        const VoxelSums& v = sums_[i];
        out[0] = corners_[3 * i] + v.sx / v.count;
        out[1] = corners_[3 * i + 1] + v.sy / v.count;
        out[2] = corners_[3 * i + 2] + v.sz / v.count;
    }

    // survey/surface.py's rule: each kept mean moved onto the plane of the count-weighted
    // means of its 3×3×3 kept voxels, when their smallest scatter eigenvalue is under
    // `flatness` times the middle one; one position per voxel (index order; others unset).
    // The kept voxels are swept in key order (x, y, z with z lowest), so the voxels of one
    // (x+dx, y+dy) column next to a voxel are consecutive and each of the 9 columns is a
    // cursor that only moves forward: sequential reads instead of 27 scattered look-ups.
    std::vector<double> onto_planes(int64_t min_scans, double flatness) const {
        std::vector<std::pair<int64_t, int32_t>> order;
        order.reserve(sums_.size());
        for (size_t i = 0; i < sums_.size(); ++i)
            if (kept(sums_[i], min_scans)) order.push_back({key_at(i), static_cast<int32_t>(i)});
        std::sort(order.begin(), order.end());
        const size_t K = order.size();
        std::vector<double> m(3 * K), w(K);
        for (size_t q = 0; q < K; ++q) {
            mean(static_cast<size_t>(order[q].second), &m[3 * q]);
            w[q] = sums_[static_cast<size_t>(order[q].second)].count;
        }
        std::vector<double> out(3 * sums_.size(), 0.0);
        size_t cursor[9] = {0, 0, 0, 0, 0, 0, 0, 0, 0};
        for (size_t q = 0; q < K; ++q) {
            double sw = 0, s1[3] = {0, 0, 0}, s2[3][3] = {{0, 0, 0}, {0, 0, 0}, {0, 0, 0}};
            for (int col = 0; col < 9; ++col) {
                const int64_t dx = col / 3 - 1, dy = col % 3 - 1;
                const int64_t lo = order[q].first + dx * (int64_t(1) << (2 * kVoxelBits)) +
                                   dy * (int64_t(1) << kVoxelBits) - 1;
                size_t& c = cursor[col];
                while (c < K && order[c].first < lo) ++c;
                for (size_t r = c; r < K && order[r].first <= lo + 2; ++r) {
                    const double* x = &m[3 * r];
                    sw += w[r];
                    for (int a = 0; a < 3; ++a) {
                        s1[a] += w[r] * x[a];
                        for (int b = 0; b < 3; ++b) s2[a][b] += w[r] * x[a] * x[b];
                    }
                }
            }
            double* x = &out[3 * static_cast<size_t>(order[q].second)];
            std::copy(&m[3 * q], &m[3 * q] + 3, x);
            double cen[3], cov[3][3], lam[3], n[3];
            for (int a = 0; a < 3; ++a) cen[a] = s1[a] / sw;
            for (int a = 0; a < 3; ++a)
                for (int b = 0; b < 3; ++b) cov[a][b] = s2[a][b] / sw - cen[a] * cen[b];
            smallest_eigen(cov, lam, n);
            if (!(lam[0] < flatness * lam[1])) continue;
            const double off =
                (x[0] - cen[0]) * n[0] + (x[1] - cen[1]) * n[1] + (x[2] - cen[2]) * n[2];
            for (int a = 0; a < 3; ++a) x[a] -= off * n[a];
        }
        return out;
    }

    int64_t key_at(size_t i) const {
        int64_t k[3];
        for (int a = 0; a < 3; ++a) k[a] = std::llround(corners_[3 * i + a] * inv_);
        return pack_voxel(k);
    }

    static constexpr int64_t kNoVoxel = std::numeric_limits<int64_t>::min();

    void prefetch_sums(int32_t idx) const {
#if defined(__GNUC__)
        __builtin_prefetch(&sums_[static_cast<size_t>(idx)]);
#else
        (void)idx;
#endif
    }

    static int64_t unpack_axis(int64_t key, int a) {
        const int shift = (2 - a) * kVoxelBits;
        return ((key >> shift) & ((int64_t(1) << kVoxelBits) - 1)) - kVoxelHalf;
    }

    static int64_t pack_voxel(const int64_t k[3]) {
        return ((k[0] + kVoxelHalf) << (2 * kVoxelBits)) | ((k[1] + kVoxelHalf) << kVoxelBits) |
               (k[2] + kVoxelHalf);
    }

    // The voxel of a point and the point's offset from its corner; false when out of range.
    bool cell_of(const double* p, int64_t k[3], double off[3]) const {
        for (int a = 0; a < 3; ++a) {
            const double q = std::floor(p[a] * inv_);
            if (!(q >= -double(kVoxelHalf) && q < double(kVoxelHalf))) return false;
            k[a] = static_cast<int64_t>(q);
            off[a] = p[a] - q * voxel_;
        }
        return true;
    }

    double voxel_, inv_;
    FlatMap<int32_t> index_;
    std::vector<VoxelSums> sums_;
    std::vector<double> corners_;  // each voxel's corner (kept apart: the sums stay hot)
};

// ------------------------------------------------------------------ survey tiles
// The final pass's tiles (survey/tiles.py): each scan's points at their final pose, as
// float32 offsets from `origin` (the position every tile agrees on), bucketed by the tile of
// `edge` voxels holding their voxel, and copied into each neighbouring tile whose face lies
// within `halo` voxels. take() hands back the buffered records grouped by tile, in key order,
// each tile's records in the order they came (a stable counting sort), and empties the buffer.

class TileBuffer {
public:
    TileBuffer(const carray<double>& origin, double unit, int64_t edge, int64_t halo,
               int64_t capacity)
        : inv_(1.0 / unit), edge_(edge), halo_(halo) {
        if (origin.size() != 3 || !(unit > 0) || edge < 1 || halo < 0 || edge < 2 * halo + 1)
            throw std::invalid_argument("TileBuffer: origin (3,), unit > 0, edge > 2 halo");
        for (int a = 0; a < 3; ++a) origin_[a] = origin.data()[a];
        // the buffer's room, kept from one take() to the next (a flush is at about this size)
        const auto cap = static_cast<size_t>(std::max<int64_t>(capacity, 0));
        recs_.reserve(cap);
        keys_.reserve(cap);
    }

    void add(const carray<double>& pts, const carray<float>& dt, const carray<float>& inten,
             int64_t scan) {
        const int64_t n = pts.ndim() == 2 && pts.shape(1) == 3 ? pts.shape(0) : -1;
        if (n < 0 || dt.size() != n || inten.size() != n)
            throw std::invalid_argument("TileBuffer.add: points (N, 3), N times and intensities");
        const double* p = pts.data();
        const float* t = dt.data();
        const float* it = inten.data();
        put(n, scan, [&](int64_t i, double q[3], float& d, float& in) {
            for (int a = 0; a < 3; ++a) q[a] = p[3 * i + a];
            d = t[i], in = it[i];
        });
    }

    // One scan's store records (survey/store.py's RECORD rows (N, 5) float32: x y z in the
    // world at the odometry pose, dt, intensity) as they are written while mapping: the tiles
    // filled on the survey's thread, the same records add() makes of the float64 points.
    void add_stored(const carray<float>& rows, int64_t scan) {
        const int64_t n = rows.ndim() == 2 && rows.shape(1) == 5 ? rows.shape(0) : -1;
        if (n < 0) throw std::invalid_argument("TileBuffer.add_stored: store records (N, 5)");
        const float* r = rows.data();
        put(n, scan, [&](int64_t i, double q[3], float& d, float& in) {
            for (int a = 0; a < 3; ++a) q[a] = double(r[5 * i + a]);
            d = r[5 * i + 3], in = r[5 * i + 4];
        });
    }

    // The records of n points (`point(i, xyz, dt, intensity)` gives the i-th), halo copies
    // included, appended to the buffer without the GIL.
    template <class Point>
    void put(int64_t n, int64_t scan, const Point& point) {
        if (scan < 0 || scan > std::numeric_limits<int32_t>::max())
            throw std::invalid_argument("TileBuffer.add: scan index out of range");
        bool in_range = true;
        {
            py::gil_scoped_release release;
            for (int64_t i = 0; i < n; ++i) {
                double p[3];
                float d, in;
                point(i, p, d, in);
                TileRecord r{0, 0, 0, d, in, static_cast<uint32_t>(scan)};
                float* rel[3] = {&r.x, &r.y, &r.z};
                int64_t tile[3], side[3];
                for (int a = 0; a < 3; ++a) {
                    *rel[a] = static_cast<float>(p[a] - origin_[a]);
                    const double q = std::floor((double(*rel[a]) + origin_[a]) * inv_);
                    if (!(std::fabs(q) < double(int64_t(1) << 40))) {
                        in_range = false;
                        break;
                    }
                    const auto v = static_cast<int64_t>(q);
                    tile[a] = floor_div(v, edge_);
                    const int64_t at = v - tile[a] * edge_;
                    side[a] = at < halo_ ? -1 : (at >= edge_ - halo_ ? 1 : 0);
                }
                if (!in_range) break;
                for (int mask = 0; mask < 8; ++mask) {
                    int64_t k[3];
                    bool ok = true;
                    for (int a = 0; a < 3; ++a) {
                        const bool moved = (mask >> a) & 1;
                        if (moved && side[a] == 0) ok = false;
                        k[a] = tile[a] + (moved ? side[a] : 0);
                    }
                    if (!ok) continue;
                    if (!pack_tile(k, keys_)) in_range = false;
                    recs_.push_back(r);
                }
                if (!in_range) break;
            }
        }
        if (!in_range) {
            keys_.resize(recs_.size());
            throw std::invalid_argument("a point lies beyond the survey tiles' range");
        }
    }

    size_t size() const { return recs_.size(); }
    size_t bytes() const { return recs_.capacity() * sizeof(TileRecord) + keys_.capacity() * 8; }

    // (tile keys (T,) ascending, records per tile (T,), records (M, 6) uint32 grouped by tile)
    py::tuple take() {
        const size_t m = recs_.size();
        std::vector<int64_t> tiles;
        std::vector<int64_t> counts;
        py::array_t<uint32_t> out({static_cast<py::ssize_t>(m), py::ssize_t(6)});
        {
            py::gil_scoped_release release;
            FlatMap<int32_t> index(64);
            std::vector<int32_t> slot(m);
            for (size_t i = 0; i < m; ++i) {
                bool inserted;
                int32_t& s = index.find_or_insert(keys_[i], -1, inserted);
                if (inserted) s = static_cast<int32_t>(tiles.size()), tiles.push_back(keys_[i]);
                slot[i] = s;
            }
            std::vector<int32_t> order(tiles.size());
            for (size_t j = 0; j < order.size(); ++j) order[j] = static_cast<int32_t>(j);
            std::sort(order.begin(), order.end(),
                      [&](int32_t a, int32_t b) { return tiles[a] < tiles[b]; });
            std::vector<int64_t> rank(tiles.size()), start(tiles.size());
            counts.assign(tiles.size(), 0);
            for (size_t j = 0; j < order.size(); ++j)
                rank[static_cast<size_t>(order[j])] = int64_t(j);
            for (size_t i = 0; i < m; ++i) counts[static_cast<size_t>(rank[slot[i]])] += 1;
            int64_t at = 0;
            for (size_t j = 0; j < counts.size(); ++j) start[j] = at, at += counts[j];
            auto* dst = reinterpret_cast<TileRecord*>(out.mutable_data());
            for (size_t i = 0; i < m; ++i)
                dst[start[static_cast<size_t>(rank[slot[i]])]++] = recs_[i];
            std::vector<int64_t> sorted(tiles.size());
            for (size_t j = 0; j < order.size(); ++j)
                sorted[j] = tiles[static_cast<size_t>(order[j])];
            tiles.swap(sorted);
            recs_.clear();
            keys_.clear();
        }
        return py::make_tuple(to_array(tiles), to_array(counts), out);
    }

private:
    static int64_t floor_div(int64_t v, int64_t d) {
        const int64_t q = v / d;
        return (v % d != 0 && ((v < 0) != (d < 0))) ? q - 1 : q;
    }

    // survey/tiles.py's pack_tiles: 21 bits per axis, x highest
    static bool pack_tile(const int64_t k[3], std::vector<int64_t>& keys) {
        constexpr int64_t half = int64_t(1) << 20;
        for (int a = 0; a < 3; ++a)
            if (k[a] < -half || k[a] >= half) {
                keys.push_back(0);
                return false;
            }
        keys.push_back(((k[0] + half) << 42) | ((k[1] + half) << 21) | (k[2] + half));
        return true;
    }

    double origin_[3];
    double inv_;
    int64_t edge_, halo_;
    std::vector<int64_t> keys_;
    std::vector<TileRecord> recs_;
};

// ------------------------------------------------------------------ scan store records
// One scan's store records (survey/store.py's RECORD: x y z dt intensity, float32
// little-endian) and its reach (the farthest point from `origin`), in one pass over the
// points while mapping: the store costs the estimator's thread a copy, not numpy passes.
py::tuple store_records(const py::array_t<float, py::array::c_style | py::array::forcecast>& pts,
                        const carray<double>& times, double stamp, const carray<float>& inten,
                        const carray<double>& origin) {
    const int64_t n = pts.ndim() == 2 && pts.shape(1) == 3 ? pts.shape(0) : -1;
    if (n < 0 || times.size() != n || inten.size() != n || origin.size() != 3)
        throw std::invalid_argument("store_records: points (N, 3), N times and intensities");
    py::array_t<float> out({static_cast<py::ssize_t>(n), py::ssize_t(5)});
    float* o = out.mutable_data();
    const float* p = pts.data();
    const double* t = times.data();
    const float* it = inten.data();
    const double o3[3] = {origin.data()[0], origin.data()[1], origin.data()[2]};
    double far2 = 0.0;
    // The GIL is kept: tens of microseconds, less than handing it to the grid's thread and
    // waiting for it back.
    for (int64_t i = 0; i < n; ++i) {
        double d2 = 0.0;
        for (int a = 0; a < 3; ++a) {
            o[5 * i + a] = p[3 * i + a];
            const double d = double(p[3 * i + a]) - o3[a];
            d2 += d * d;
        }
        o[5 * i + 3] = static_cast<float>(t[i] - stamp);
        o[5 * i + 4] = it[i];
        far2 = std::max(far2, d2);
    }
    return py::make_tuple(out, std::sqrt(far2));
}

}  // namespace

PYBIND11_MODULE(_grid_core, m) {
    m.doc() = "luojia-map occupancy core: ray casting and log-odds updates without the GIL";
    py::class_<ScanCells>(m, "ScanCells", "The cells one scan updates (from cast_points).")
        .def_readonly("in_range", &ScanCells::in_range)
        .def_readonly("num_points", &ScanCells::num_points)
        .def_property_readonly("num_free", [](const ScanCells& s) { return s.free_cells.size(); })
        .def_property_readonly("num_hit", [](const ScanCells& s) { return s.hit_cells.size(); })
        .def_property_readonly("num_void", [](const ScanCells& s) { return s.void_cells.size(); })
        .def_property_readonly("void_keys",
                               [](const ScanCells& s) { return cell_keys(s, s.void_cells); })
        .def_property_readonly("missing_free",
                               [](const ScanCells& s) { return to_array(s.missing_free); })
        .def_property_readonly("missing_hit",
                               [](const ScanCells& s) { return to_array(s.missing_hit); })
        .def_property_readonly("free_keys",
                               [](const ScanCells& s) { return cell_keys(s, s.free_cells); })
        .def_property_readonly("hit_keys",
                               [](const ScanCells& s) { return cell_keys(s, s.hit_cells); });
    m.def("cast_points", &cast_points, py::arg("points"), py::arg("origin"), py::arg("max_range"),
          py::arg("inv"), py::arg("free_ray_voxel"), py::arg("step"), py::arg("bkeys"),
          py::arg("void_margin") = 1.0f, py::arg("void_fraction") = 0.0f, py::arg("near_hit") = 1,
          "Free and hit cells of a raw cloud (finite filter, max_range truncation) and the pool "
          "blocks they lack (GIL released).");
    m.def("classify_cells", &classify_cells, py::arg("void_pool"), py::arg("hit_pool"),
          py::arg("bkeys"), py::arg("bslot"), py::arg("slot_bkey"), py::arg("nblocks"),
          py::arg("min_void"), py::arg("ratio"), py::arg("guard"), py::arg("floor") = 1.0,
          "1 in each dynamic cell: seen through by at least min_void scans and ratio times as "
          "many as hit it, with no surface neighbour (hit over guard times as often as seen "
          "through, plus one); else 0 (GIL released).");
    m.def("lookup_cells", &lookup_cells, py::arg("points"), py::arg("inv"), py::arg("pool"),
          py::arg("bkeys"), py::arg("bslot"),
          "The uint8 pool value of each point's cell, 0 where no block holds it.");
    m.def("lookup_records", &lookup_records, py::arg("rows"), py::arg("origin"), py::arg("inv"),
          py::arg("pool"), py::arg("bkeys"), py::arg("bslot"),
          "lookup_cells of the final pass's tile records (float32 offsets from origin).");
    py::class_<VoxelCloud>(m, "VoxelCloud",
                           "Voxel sums of the survey cloud: mean position and intensity, first "
                           "time and scan, points and scans per voxel.")
        .def(py::init<double>(), py::arg("voxel"))
        .def("add", &VoxelCloud::add, py::arg("points"), py::arg("intensity"), py::arg("times"),
             py::arg("scan"), py::arg("skip") = py::none())
        .def("add_scans", &VoxelCloud::add_scans, py::arg("points"), py::arg("intensity"),
             py::arg("times"), py::arg("scans"))
        .def("add_records", &VoxelCloud::add_records, py::arg("rows"), py::arg("origin"),
             py::arg("stamps"), py::arg("skip") = py::none())
        .def("counts", &VoxelCloud::counts)
        .def("confirmed_by_two", &VoxelCloud::confirmed_by_two, py::arg("cell"))
        .def("centres", &VoxelCloud::centres)
        .def("exclude", &VoxelCloud::exclude, py::arg("mask"))
        .def("scans_at", &VoxelCloud::scans_at, py::arg("points"))
        .def("voxels", &VoxelCloud::voxels, py::arg("min_scans"), py::arg("flatness") = 0.0)
        .def("points_below", &VoxelCloud::points_below, py::arg("min_scans"))
        .def_property_readonly("bytes", &VoxelCloud::bytes)
        .def("__len__", &VoxelCloud::size);
    py::class_<TileBuffer>(m, "TileBuffer",
                           "Survey points bucketed by tile, with halo copies (survey/tiles.py).")
        .def(py::init<const carray<double>&, double, int64_t, int64_t, int64_t>(),
             py::arg("origin"), py::arg("unit"), py::arg("edge"), py::arg("halo"),
             py::arg("capacity") = 0)
        .def("add", &TileBuffer::add, py::arg("points"), py::arg("dt"), py::arg("intensity"),
             py::arg("scan"))
        .def("add_stored", &TileBuffer::add_stored, py::arg("rows"), py::arg("scan"))
        .def("take", &TileBuffer::take)
        .def_property_readonly("bytes", &TileBuffer::bytes)
        .def("__len__", &TileBuffer::size);
    m.def("store_records", &store_records, py::arg("points"), py::arg("times"), py::arg("stamp"),
          py::arg("intensity"), py::arg("origin"),
          "(N, 5) float32 rows x y z (time - stamp) intensity of a scan, and its farthest point "
          "from origin.");
    m.def("apply_scan", &apply_scan, py::arg("scan"), py::arg("pool"), py::arg("bkeys"),
          py::arg("bslot"), py::arg("l_miss"), py::arg("l_hit"), py::arg("l_min"), py::arg("l_max"),
          py::arg("void_pool") = py::none(), py::arg("hit_pool") = py::none(),
          "Clamped log-odds updates of a cast scan into the pool, and one more scan of evidence "
          "in each seen-through and hit cell of the uint16 pools when given (GIL released).");
}
