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

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <limits>
#include <memory>
#include <stdexcept>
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

template <class Flags>
void mark_cells(const CastInput& in, const double low[3], const int64_t dims[3], Flags& flags,
                std::vector<Coord>& free, std::vector<Coord>& hits) {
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
    for (const Segment& s : segs) {
        const float ux = unit[3 * s.ray], uy = unit[3 * s.ray + 1], uz = unit[3 * s.ray + 2];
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
            count += old == 0;
        }
    }
    free.resize(count);
}

// Zero every flag mark_cells set: the returns' cells and the free cells it listed (a cell
// is flagged first either as a return's or, new, by a ray, and then listed).
template <class Flags>
void clear_cells(const CastInput& in, const double low[3], const int64_t dims[3], Flags& flags,
                 const std::vector<Coord>& free) {
    const BoxIndex at(dims);
    for (int64_t i = 0; i < in.n; ++i) {
        int64_t c[3];
        return_cell(in, i, low, c);
        flags[at(c[0], c[1], c[2])] = 0;
    }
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
    double low[3];
    int64_t dims[3], base[3];
    for (int a = 0; a < 3; ++a) {
        low[a] = std::floor(mn[a]) - 1.0;
        dims[a] = static_cast<int64_t>(std::floor(mx[a]) - low[a] + 2.0);
        base[a] = static_cast<int64_t>(low[a]) + kKeyOffset;
    }
    const int64_t n_box = dims[0] * dims[1] * dims[2];
    std::vector<Coord> free, hits;
    if (n_box <= kDenseBoxCells) {
        DenseFlags flags(n_box);
        mark_cells(in, low, dims, flags, free, hits);
        clear_cells(in, low, dims, flags, free);
    } else {
        SparseFlags flags(static_cast<size_t>(8 * in.n));
        mark_cells(in, low, dims, flags, free, hits);
    }
    BlockMemo memo(base, dims);
    to_cells(free, base, memo, in, out, out.free_cells, out.missing_free);
    to_cells(hits, base, memo, in, out, out.hit_cells, out.missing_hit);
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
                      double inv, double free_ray_voxel, float step, const carray<int64_t>& bkeys) {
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
                 nkeys};
    return cast(in);
}

void apply_scan(ScanCells& scan, py::array pool_obj, const carray<int64_t>& bkeys,
                const carray<int64_t>& bslot, double l_miss, double l_hit, double l_min,
                double l_max) {
    // The pool is written in place: no forcecast copy.
    auto pool = py::array_t<float>::ensure(pool_obj);
    if (!pool || !pool_obj.dtype().is(py::dtype::of<float>()) || pool.ndim() != 2 ||
        pool.shape(1) != kBlockCells || !(pool.flags() & py::array::c_style) || !pool.writeable())
        throw std::invalid_argument(
            "pool must be a writeable C-contiguous float32 (M, 4096) array");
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
        for (size_t b = 0; b < block.size() && ok; ++b) {
            const int64_t* p = std::lower_bound(keys, keys + nkeys, scan.block_keys[b]);
            ok = p != keys + nkeys && *p == scan.block_keys[b] && slots[p - keys] >= 0 &&
                 slots[p - keys] < rows;
            if (ok) block[b] = cells + slots[p - keys] * kBlockCells;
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

}  // namespace

PYBIND11_MODULE(_grid_core, m) {
    m.doc() = "luojia-map occupancy core: ray casting and log-odds updates without the GIL";
    py::class_<ScanCells>(m, "ScanCells", "The cells one scan updates (from cast_points).")
        .def_readonly("in_range", &ScanCells::in_range)
        .def_readonly("num_points", &ScanCells::num_points)
        .def_property_readonly("num_free", [](const ScanCells& s) { return s.free_cells.size(); })
        .def_property_readonly("num_hit", [](const ScanCells& s) { return s.hit_cells.size(); })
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
          "Free and hit cells of a raw cloud (finite filter, max_range truncation) and the pool "
          "blocks they lack (GIL released).");
    m.def("apply_scan", &apply_scan, py::arg("scan"), py::arg("pool"), py::arg("bkeys"),
          py::arg("bslot"), py::arg("l_miss"), py::arg("l_hit"), py::arg("l_min"), py::arg("l_max"),
          "Clamped log-odds updates of a cast scan into the pool (GIL released).");
}
