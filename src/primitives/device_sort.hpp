// Owns: the host side of the chunked primitives in kernels/primitives/ — exclusive scan of uint arrays and
// the stable LSD radix sort of (uint key, uint value) pairs — shared by the splatting engine and the losses.
#pragma once

#include <cstdint>

#include "host/runtime.hpp"

namespace vgr {

class DeviceSort {
public:
    // radix_bits: the digit width of the sort's passes, 4 or 8; 0 chooses by device (8 on CPU devices: half
    // the passes over the data; 4 elsewhere, a histogram small enough for registers), $VGR_RADIX_BITS
    // overriding the choice.
    explicit DeviceSort(Runtime& rt, int radix_bits = 0);
    // Exclusive scan of in[0..n) into out (may alias); the total stays on the device in total() and is
    // also returned when read_total (one 4-byte read).
    uint32_t scan(const Buffer<uint32_t>& in, Buffer<uint32_t>& out, size_t n, bool read_total = true);
    // Sorts (keys, vals)[0..n) stably by the keys, which must be below 2^bits, in place (the passes cover
    // `bits` rounded up to whole digits); keys_tmp / vals_tmp are scratch of at least n.
    void sort_pairs(Buffer<uint32_t>& keys, Buffer<uint32_t>& vals, Buffer<uint32_t>& keys_tmp,
                    Buffer<uint32_t>& vals_tmp, size_t n, int bits);
    const Buffer<uint32_t>& total() const { return total_; }
    size_t chunks() const { return chunks_; }
    int radix_bits() const { return radix_bits_; }

private:
    Runtime& rt_;
    size_t chunks_ = 256, wg_ = 64, scan_wg_ = 64;
    int radix_bits_ = 4;
    size_t sort_chunks_ = 256, sort_wg_ = 64;  // the radix passes' chunks and work-group
    Kernel k_sums_, k_serial_, k_apply_, k_count_, k_scatter_;
    Buffer<uint32_t> chunk_sums_, total_, counts_;
};

}  // namespace vgr
