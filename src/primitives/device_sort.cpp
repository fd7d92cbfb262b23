// Owns: DeviceSort (device_sort.hpp): launch sizes and the pass loop of the chunked scan and radix sort.
#include "primitives/device_sort.hpp"

#include <algorithm>
#include <string>

#include "host/device.hpp"

namespace vgr {

DeviceSort::DeviceSort(Runtime& rt, int radix_bits) : rt_(rt) {
    const auto& dev = rt.device();
    wg_ = std::min<size_t>(64, dev.max_work_group_size);
    chunks_ = round_up(std::clamp<size_t>((size_t)dev.compute_units * 256, 256, 16384), wg_);
    if (radix_bits == 0) {
        radix_bits = dev.type == "cpu" ? 8 : 4;
        if (const int c = env_choice("VGR_RADIX_BITS", "4", "8"); c >= 0) radix_bits = c == 0 ? 4 : 8;
    }
    if (radix_bits != 4 && radix_bits != 8) throw InputError("radix digits of 4 or 8 bits, got " + std::to_string(radix_bits));
    radix_bits_ = radix_bits;
    // 8-bit digits (CPU devices): a 256-bin histogram a work-item, so few chunks, each one work-group's
    // item, keep the counts' scan short (256 x chunks); 4-bit digits: the scan's chunks.
    sort_chunks_ = radix_bits == 8 ? std::max<size_t>(8, (size_t)dev.compute_units * 8) : chunks_;
    sort_wg_ = radix_bits == 8 ? 1 : wg_;
    k_sums_ = rt.kernel("primitives/scan.cl", "scan_chunk_sums");
    // The scan of the chunk sums: one work-group, as wide as the device allows (up to 256).
    scan_wg_ = 1;
    while (scan_wg_ * 2 <= std::min<size_t>(256, dev.max_work_group_size)) scan_wg_ *= 2;
    for (;;) {
        k_serial_ = rt.kernel("primitives/scan.cl", "scan_sums_group", "-DSCAN_WG=" + std::to_string(scan_wg_));
        if (scan_wg_ == 1 || k_serial_.max_work_group() >= scan_wg_) break;
        scan_wg_ /= 2;  // the kernel's limit is below the device's: rebuild narrower
    }
    k_apply_ = rt.kernel("primitives/scan.cl", "scan_chunk_apply");
    const std::string digits = "-DRADIX_BITS=" + std::to_string(radix_bits_);
    k_count_ = rt.kernel("primitives/radix_sort.cl", "radix_count", digits);
    k_scatter_ = rt.kernel("primitives/radix_sort.cl", "radix_scatter", digits);
    chunk_sums_ = rt.alloc<uint32_t>(chunks_, "scan.chunk_sums");
    total_ = rt.alloc<uint32_t>(1, "scan.total");
    counts_ = rt.alloc<uint32_t>(((size_t)1 << radix_bits_) * sort_chunks_, "radix.counts");
}

uint32_t DeviceSort::scan(const Buffer<uint32_t>& in, Buffer<uint32_t>& out, size_t n, bool read_total) {
    const uint32_t nn = (uint32_t)n, chunk = (uint32_t)((n + chunks_ - 1) / chunks_);
    k_sums_.args(nn, chunk, in, chunk_sums_);
    rt_.launch(k_sums_, Range(chunks_), Range(wg_));
    k_serial_.args((uint32_t)chunks_, chunk_sums_, total_);
    rt_.launch(k_serial_, Range(scan_wg_), Range(scan_wg_));
    k_apply_.args(nn, chunk, in, chunk_sums_, out);
    rt_.launch(k_apply_, Range(chunks_), Range(wg_));
    return read_total ? rt_.read(total_)[0] : 0u;
}

void DeviceSort::sort_pairs(Buffer<uint32_t>& keys, Buffer<uint32_t>& vals, Buffer<uint32_t>& keys_tmp,
                            Buffer<uint32_t>& vals_tmp, size_t n, int bits) {
    if (n <= 1) return;
    const uint32_t nn = (uint32_t)n, chunk = (uint32_t)((n + sort_chunks_ - 1) / sort_chunks_);
    const int passes = (bits + radix_bits_ - 1) / radix_bits_;
    const size_t ncounts = ((size_t)1 << radix_bits_) * sort_chunks_;
    Buffer<uint32_t>*ka = &keys, *va = &vals, *kb = &keys_tmp, *vb = &vals_tmp;
    for (int p = 0; p < passes; ++p) {
        const uint32_t shift = (uint32_t)(radix_bits_ * p);
        k_count_.args(nn, chunk, shift, *ka, counts_);
        rt_.launch(k_count_, Range(sort_chunks_), Range(sort_wg_));
        scan(counts_, counts_, ncounts, false);
        k_scatter_.args(nn, chunk, shift, *ka, *va, counts_, *kb, *vb);
        rt_.launch(k_scatter_, Range(sort_chunks_), Range(sort_wg_));
        std::swap(ka, kb);
        std::swap(va, vb);
    }
    if (ka != &keys) {
        rt_.copy(*ka, keys, n);
        rt_.copy(*va, vals, n);
    }
}

}  // namespace vgr
