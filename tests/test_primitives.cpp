// Owns: tests of src/primitives/ (DeviceSort): the chunked exclusive scan and the stable radix sort, with
// 4- and 8-bit digits, against std:: on every device present.
#include <algorithm>
#include <numeric>
#include <random>

#include "primitives/device_sort.hpp"
#include "test_devices.hpp"

using namespace vgr;
using vgr::test::for_each_device;

TEST_CASE("primitives: the radix sort is stable and sorts like std::stable_sort with 4- and 8-bit digits") {
    for_each_device([](Runtime& rt) {
        for (const int digit : {4, 8}) {
            DeviceSort sort(rt, digit);
            REQUIRE(sort.radix_bits() == digit);
            // Sizes around the chunking (0, 1, a few, not a multiple of anything, large), and key widths
            // that are and are not whole digits; few distinct keys so that stability is tested.
            for (const size_t n : {size_t(0), size_t(1), size_t(7), size_t(1000), size_t(100003)}) {
                for (const int bits : {1, 9, 13, 32}) {
                    INFO(digit << "-bit digits, n " << n << ", " << bits << "-bit keys");
                    std::mt19937 rng((uint32_t)(n * 31 + bits));
                    const uint64_t range = bits == 32 ? (1ull << 32) : (1ull << bits);
                    const uint32_t distinct = (uint32_t)std::min<uint64_t>(range, 50);
                    std::vector<uint32_t> pool(distinct);
                    for (auto& p : pool) p = (uint32_t)(rng() % range);
                    std::vector<uint32_t> keys(n), vals(n);
                    for (size_t i = 0; i < n; ++i) keys[i] = pool[rng() % distinct];
                    std::iota(vals.begin(), vals.end(), 0u);
                    auto dk = rt.upload(keys.empty() ? std::vector<uint32_t>{0u} : keys, "keys");
                    auto dv = rt.upload(vals.empty() ? std::vector<uint32_t>{0u} : vals, "vals");
                    auto kt = rt.alloc<uint32_t>(std::max<size_t>(n, 1), "keys_tmp");
                    auto vt = rt.alloc<uint32_t>(std::max<size_t>(n, 1), "vals_tmp");
                    sort.sort_pairs(dk, dv, kt, vt, n, bits);
                    std::vector<size_t> order(n);
                    std::iota(order.begin(), order.end(), size_t(0));
                    std::stable_sort(order.begin(), order.end(), [&](size_t a, size_t b) { return keys[a] < keys[b]; });
                    const auto gk = rt.read(dk), gv = rt.read(dv);
                    size_t bad = 0;
                    for (size_t i = 0; i < n; ++i) bad += gk[i] != keys[order[i]] || gv[i] != (uint32_t)order[i];
                    CHECK(bad == 0);
                }
            }
        }
    });
}

TEST_CASE("primitives: the exclusive scan and its total match std::exclusive_scan") {
    for_each_device([](Runtime& rt) {
        DeviceSort sort(rt);
        for (const size_t n : {size_t(1), size_t(5), size_t(4096), size_t(70001)}) {
            INFO("n " << n);
            std::mt19937 rng((uint32_t)n);
            std::vector<uint32_t> in(n);
            for (auto& v : in) v = rng() % 9;
            std::vector<uint32_t> want(n);
            std::exclusive_scan(in.begin(), in.end(), want.begin(), 0u);
            auto din = rt.upload(in, "in");
            auto dout = rt.alloc<uint32_t>(n, "out");
            const uint32_t total = sort.scan(din, dout, n, true);
            CHECK(total == want.back() + in.back());
            CHECK(rt.read(dout) == want);
        }
    });
}

TEST_CASE("primitives: a digit width other than 4 or 8 is refused") {
    for_each_device([](Runtime& rt) { CHECK_THROWS_WITH_AS(DeviceSort(rt, 5), "radix digits of 4 or 8 bits, got 5", InputError); });
}
