// Open-addressing hash map from int64 keys (linear probing, Fibonacci hashing), shared by the
// compiled cores: dedup sets whose keys are too spread for an array (ray cells, direction
// bins, voxels of a scan) and the thinned map's cell table.
#pragma once

#include <cstddef>
#include <cstdint>
#include <limits>
#include <vector>

namespace luojia {

template <class V>
class FlatMap {
public:
    explicit FlatMap(size_t expected = 0) { clear(expected); }

    // The value of `key`, inserting `init` when absent (`inserted` says which). The reference
    // stays valid until the next insertion.
    V& find_or_insert(int64_t key, V init, bool& inserted) {
        if (2 * (size_ + 1) > slots_.size()) grow();
        size_t i = slot_of(key);
        while (slots_[i].key != kEmpty) {
            if (slots_[i].key == key) {
                inserted = false;
                return slots_[i].val;
            }
            i = (i + 1) & mask_;
        }
        slots_[i] = {key, init};
        ++size_;
        inserted = true;
        return slots_[i].val;
    }

    V& operator[](int64_t key) {
        bool inserted;
        return find_or_insert(key, V{}, inserted);
    }

    // The value of `key`, or nullptr; one probe sequence, the key and value side by side.
    const V* find(int64_t key) const {
        for (size_t i = slot_of(key);; i = (i + 1) & mask_) {
            if (slots_[i].key == key) return &slots_[i].val;
            if (slots_[i].key == kEmpty) return nullptr;
        }
    }

    size_t size() const { return size_; }

    // Ask for `key`'s first slot to be brought into cache (a hint: a look-up some steps
    // ahead of a loop over scattered keys then finds it there).
    void prefetch(int64_t key) const {
#if defined(__GNUC__)
        __builtin_prefetch(&slots_[slot_of(key)]);
#else
        (void)key;
#endif
    }

    // Empty, with room for `expected` keys before the first growth.
    void clear(size_t expected = 0) {
        size_t cap = 16;
        while (cap < 2 * expected) cap <<= 1;
        reset(cap);
    }

    template <class F>
    void for_each(F f) const {
        for (const Slot& s : slots_)
            if (s.key != kEmpty) f(s.key, s.val);
    }

private:
    static constexpr int64_t kEmpty = std::numeric_limits<int64_t>::min();

    struct Slot {
        int64_t key;
        V val;
    };

    size_t slot_of(int64_t key) const {
        return static_cast<size_t>((static_cast<uint64_t>(key) * 0x9E3779B97F4A7C15ull) >> shift_) &
               mask_;
    }

    void reset(size_t cap) {
        slots_.assign(cap, Slot{kEmpty, V{}});
        mask_ = cap - 1;
        int bits = 0;
        while ((size_t(1) << bits) < cap) ++bits;
        shift_ = 64 - bits;
        size_ = 0;
    }

    void grow() {
        std::vector<Slot> old;
        old.swap(slots_);
        reset(2 * old.size());
        for (const Slot& s : old) {
            if (s.key == kEmpty) continue;
            size_t j = slot_of(s.key);
            while (slots_[j].key != kEmpty) j = (j + 1) & mask_;
            slots_[j] = s;
            ++size_;
        }
    }

    std::vector<Slot> slots_;
    size_t mask_ = 0, size_ = 0;
    int shift_ = 0;
};

}  // namespace luojia
