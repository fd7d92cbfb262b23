// Owns: tests of host/ — device discovery and selection, program build and caches, buffers, launch
// checks and the CLBlast bridge, on every device present.
#include <filesystem>
#include <fstream>
#include <random>
#include <unistd.h>

#include "host/blas.hpp"
#include "scratch_dir.hpp"
#include "test_devices.hpp"

using namespace vgr;
namespace fs = std::filesystem;

namespace {
}  // namespace

TEST_CASE("devices: PoCL's CPU device is present and described") {
    auto devs = enumerate_devices();
    REQUIRE(!devs.empty());
    bool pocl = false;
    for (const auto& d : devs) {
        CHECK(!d.name.empty());
        CHECK(d.max_work_group_size >= 1);
        CHECK(d.compute_units >= 1);
        CHECK(d.global_mem_bytes > 0);
        if (d.implementation() == "pocl") {
            pocl = true;
            CHECK(d.type == "cpu");
        }
    }
    CHECK(pocl);
}

TEST_CASE("devices: selectors") {
    auto devs = enumerate_devices();
    REQUIRE(!devs.empty());
    auto a = select_device("auto", devs);
    bool any_gpu = false;
    for (auto& d : devs) any_gpu |= d.type == "gpu";
    if (any_gpu) CHECK(a.type == "gpu");
    else CHECK(a.implementation() == "pocl");
    CHECK(select_device("pocl", devs).implementation() == "pocl");
    CHECK(select_device("cpu", devs).type == "cpu");
    auto first = select_device(std::to_string(devs[0].platform_index) + ":" + std::to_string(devs[0].device_index), devs);
    CHECK(first.name == devs[0].name);
    CHECK(select_device("POCL", devs).implementation() == "pocl");  // case-insensitive

    // Unknown and absent choices: a clear error that lists what exists.
    try {
        select_device("no-such-vendor", devs);
        FAIL("expected DeviceSelectionError");
    } catch (const DeviceSelectionError& e) {
        const std::string msg = e.what();
        CHECK(msg.find("unknown device selector 'no-such-vendor'") != std::string::npos);
        CHECK(msg.find(devs[0].name) != std::string::npos);
    }
    CHECK_THROWS_AS(select_device("7:3", devs), DeviceSelectionError);
    CHECK_THROWS_AS(select_device("x", {}), DeviceSelectionError);
}

TEST_CASE("runtime: every embedded kernel compiles on every device") {
    test::for_each_device([](Runtime& rt) {
        const auto programs = rt.sources().programs();
        REQUIRE(!programs.empty());
        for (const auto& p : programs) {
            INFO("program " << p);
            CHECK(rt.program(p) != nullptr);
        }
    });
}

TEST_CASE("runtime: a kernel with an error yields the error with its build log") {
    test::for_each_device([](Runtime& rt) {
        const std::string bad = "__kernel void broken(__global float* x) { x[0] = undeclared_thing; }\n";
        try {
            rt.program_from_source("broken.cl", bad);
            FAIL("expected BuildError");
        } catch (const BuildError& e) {
            const std::string msg = e.what();
            CHECK(msg.find("broken.cl") != std::string::npos);
            CHECK(msg.find(rt.device().name) != std::string::npos);
            CHECK(msg.find("-cl-std=CL") != std::string::npos);
            CHECK(e.log().find("undeclared_thing") != std::string::npos);
        }
    });
}

TEST_CASE("runtime: buffers, a checked launch and profiling") {
    RuntimeOptions opts;
    opts.profiling = true;
    test::for_each_device(
        [](Runtime& rt) {
            const uint32_t n = 1000;
            std::vector<float> a(n), b(n);
            for (uint32_t i = 0; i < n; ++i) {
                a[i] = 0.5f * i;
                b[i] = 3.0f - i;
            }
            auto da = rt.upload(a, "a");
            auto db = rt.upload(b, "b");
            auto dc = rt.alloc<float>(n, "c");
            CHECK(rt.allocated_bytes() >= (long long)(3 * n * sizeof(float)));
            auto k = rt.kernel("common/smoke.cl", "add_f32");
            k.args(da, db, dc, n);
            rt.launch(k, Range(round_up(n, 64)), Range(64));
            auto c = rt.read(dc);
            for (uint32_t i = 0; i < n; ++i) REQUIRE(c[i] == a[i] + b[i]);
            auto t = rt.kernel_timings();
            REQUIRE(t.size() == 1);
            CHECK(t[0].name == "add_f32");
            CHECK(t[0].launches == 1);
            CHECK(t[0].total_ms >= 0.0);

            // Move-only buffers: the moved-from one is empty, the moved-to one works.
            Buffer<float> moved = std::move(dc);
            CHECK(dc.empty());
            CHECK(moved.size() == n);
            rt.fill(moved, 7.0f);
            CHECK(rt.read(moved, 3, 10) == std::vector<float>{7.0f, 7.0f, 7.0f});
            CHECK_THROWS_AS(rt.read(moved, 10, n - 5), LaunchError);
        },
        opts);
}

TEST_CASE("runtime: launch limits are checked before enqueueing") {
    test::for_each_device([](Runtime& rt) {
        auto k = rt.kernel("common/smoke.cl", "add_f32");
        auto buf = rt.alloc<float>(16, "x");
        k.args(buf, buf, buf, uint32_t(16));
        const size_t too_big = std::max(rt.device().max_work_group_size, k.max_work_group()) * 2;
        try {
            rt.launch(k, Range(too_big), Range(too_big));
            FAIL("expected LaunchError");
        } catch (const LaunchError& e) {
            const std::string msg = e.what();
            CHECK(msg.find("add_f32") != std::string::npos);
            CHECK(msg.find(std::to_string(too_big)) != std::string::npos);
        }
        CHECK_THROWS_AS(rt.launch(k, Range(100), Range(64)), LaunchError);  // not a multiple
        auto lk = rt.kernel(rt.program_from_source("local.cl", "__kernel void l(__local float* s) { s[0] = 1.0f; }"), "l");
        lk.args(Local{(size_t)rt.device().local_mem_bytes + 4096});
        CHECK_THROWS_AS(rt.launch(lk, Range(1), Range(1)), LaunchError);
        CHECK_THROWS_AS(rt.alloc<float>(rt.device().max_alloc_bytes, "huge"), LaunchError);
        rt.launch(k, Range(0), Range(1));  // empty launch: no-op
    });
}

TEST_CASE("runtime: a buffer argument released before the launch is refused, not launched") {
    test::for_each_device([](Runtime& rt) {
        auto k = rt.kernel("common/smoke.cl", "add_f32");
        auto a = rt.upload(std::vector<float>(16, 1.f), "a");
        auto c = rt.alloc<float>(16, "c");
        {
            auto gone = rt.upload(std::vector<float>(16, 2.f), "gone");
            k.args(a, gone, c, uint32_t(16));
        }
        try {
            rt.launch(k, Range(16));
            FAIL("expected LaunchError");
        } catch (const LaunchError& e) {
            const std::string msg = e.what();
            CHECK(msg.find("add_f32") != std::string::npos);
            CHECK(msg.find("argument 1") != std::string::npos);
            CHECK(msg.find("'gone'") != std::string::npos);
        }
        // A share keeps the memory, and so the argument, alive; setting the arguments again clears the refusal.
        auto b = rt.upload(std::vector<float>(16, 3.f), "b");
        {
            Buffer<float> shared = b.share();
            b = Buffer<float>();
            k.args(a, shared, c, uint32_t(16));
            b = std::move(shared);
        }
        rt.launch(k, Range(16));
        CHECK(rt.read(c, 2, 0) == std::vector<float>{4.f, 4.f});
        k.args(a, a, c, uint32_t(16));
        rt.launch(k, Range(16));
        CHECK(rt.read(c, 2, 0) == std::vector<float>{2.f, 2.f});
    });
}

TEST_CASE("runtime: program cache in memory and on disk, corrupt entries rebuilt") {
    const auto dir = test::scratch_dir("cache");
    const std::string src = "__kernel void twice(__global float* x) { x[get_global_id(0)] *= 2.0f; }\n";
    auto run = [&](Runtime& rt) {
        auto k = rt.kernel(rt.program_from_source("twice.cl", src), "twice");
        auto b = rt.upload(std::vector<float>{1, 2, 3, 4}, "x");
        k.args(b);
        rt.launch(k, Range(4), Range(1));
        CHECK(rt.read(b) == std::vector<float>{2, 4, 6, 8});
    };
    for (const auto& d : test::test_devices()) {
        INFO("device " << d.label());
        RuntimeOptions o;
        o.cache_dir = dir.string();
        {
            Runtime rt(d, o);
            run(rt);
            CHECK(rt.cache_stats().source_builds == 1);
            run(rt);
            CHECK(rt.cache_stats().memory_hits == 1);
            CHECK(rt.cache_stats().source_builds == 1);
        }
        std::vector<fs::path> entries;
        for (auto& e : fs::directory_iterator(dir)) entries.push_back(e.path());
        if (entries.empty()) {
            MESSAGE("device " << d.label() << " returned no program binary; disk cache not used");
            continue;
        }
        {
            Runtime rt(d, o);
            run(rt);
            CHECK(rt.cache_stats().disk_hits == 1);
            CHECK(rt.cache_stats().source_builds == 0);
        }
        // Corrupt every entry: flip bytes in the payload. The next run must rebuild and work.
        for (auto& p : entries) {
            std::fstream f(p, std::ios::in | std::ios::out | std::ios::binary);
            f.seekp(40);
            f.write("garbage!garbage!", 16);
        }
        {
            Runtime rt(d, o);
            run(rt);
            CHECK(rt.cache_stats().corrupt_entries == 1);
            CHECK(rt.cache_stats().source_builds == 1);
        }
        // Truncated entry.
        for (auto& p : entries) fs::resize_file(p, 10);
        {
            Runtime rt(d, o);
            run(rt);
            CHECK(rt.cache_stats().corrupt_entries == 1);
            CHECK(rt.cache_stats().source_builds == 1);
        }
        fs::remove_all(dir);
        fs::create_directories(dir);
    }
    fs::remove_all(dir);
}

TEST_CASE("runtime: kernel sources resolve includes once and report missing files") {
    KernelSources s({{"a.h", "#define A 1\n"}, {"b.h", "#include \"a.h\"\n#define B 2\n"},
                     {"p.cl", "#include \"a.h\"\n#include \"b.h\"\n__kernel void k() {}\n"},
                     {"bad.cl", "#include \"missing.h\"\n"}});
    const auto r = s.resolve("p.cl");
    CHECK(r.find("#define A 1") != std::string::npos);
    CHECK(r.find("#define B 2") != std::string::npos);
    CHECK(r.find("#define A 1") == r.rfind("#define A 1"));
    CHECK(s.programs() == std::vector<std::string>{"bad.cl", "p.cl"});
    CHECK_THROWS_AS(s.resolve("bad.cl"), InputError);
}

TEST_CASE("runtime: quirks reach kernels as defines") {
    test::for_each_device([](Runtime& rt) {
        const std::string src =
            "__kernel void q(__global int* o) { o[0] = VGR_HAS_FLOAT_ATOMIC_ADD; o[1] = VGR_MAX_WORK_GROUP; }\n";
        auto k = rt.kernel(rt.program_from_source("q.cl", src), "q");
        auto o = rt.alloc<int>(2, "o");
        k.args(o);
        rt.launch(k, Range(1), Range(1));
        auto v = rt.read(o);
        CHECK(v[0] == (rt.device().float_atomic_add ? 1 : 0));
        CHECK(v[1] == (int)rt.device().max_work_group_size);
    });
}

TEST_CASE("runtime: CLBlast SGEMM on the runtime's queue matches a CPU product") {
    test::for_each_device([](Runtime& rt) {
        const size_t m = 37, n = 19, k = 23;
        std::mt19937 rng(5);
        std::uniform_real_distribution<float> u(-1, 1);
        std::vector<float> a(m * k), b(k * n), c(m * n, 0.5f);
        for (auto& x : a) x = u(rng);
        for (auto& x : b) x = u(rng);
        auto da = rt.upload(a, "A");
        auto db = rt.upload(b, "B");
        auto dc = rt.upload(c, "C");
        blas::gemm(rt, false, false, m, n, k, 2.0f, da, k, db, n, 1.0f, dc, n);
        auto out = rt.read(dc);
        for (size_t i = 0; i < m; ++i)
            for (size_t j = 0; j < n; ++j) {
                double ref = 0.5;
                for (size_t l = 0; l < k; ++l) ref += 2.0 * a[i * k + l] * b[l * n + j];
                REQUIRE(out[i * n + j] == doctest::Approx(ref).epsilon(1e-4));
            }
        auto small = rt.alloc<float>(3, "small");
        CHECK_THROWS_AS(blas::gemm(rt, false, false, m, n, k, 1.0f, da, k, db, n, 0.0f, small, n), LaunchError);
    });
}
