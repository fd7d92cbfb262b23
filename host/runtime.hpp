// Owns: Runtime, the one object through which vgr uses an OpenCL device — its context and queue, the
// program cache (memory and disk), device quirks passed to kernels as defines, buffer I/O, checked
// kernel launches, profiling and the debug "finish after every launch" switch. No globals.
#pragma once

#include <atomic>
#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <type_traits>
#include <vector>

#include "host/buffer.hpp"
#include "host/device.hpp"
#include "host/kernel_sources.hpp"

namespace vgr {

struct RuntimeOptions {
    bool profiling = false;        // queue with CL_QUEUE_PROFILING_ENABLE; launches record events
    bool sync_each_launch = false; // clFinish after every launch (also $VGR_DEBUG_SYNC=1)
    bool disk_cache = true;        // program binaries under cache_dir (also $VGR_NO_DISK_CACHE=1 turns off)
    std::string cache_dir;         // default: $VGR_CACHE_DIR, else $XDG_CACHE_HOME/vgr, else ~/.cache/vgr
    std::string extra_build_options;  // appended to every program's options (e.g. -cl-fast-relaxed-math)
    bool stage_timing = false;     // set_stage() finishes the queue and adds the wall time of the stage it ends
};

// Quirks and limits detected at run time, passed to kernels as -D defines.
struct DeviceQuirks {
    bool float_atomic_add = false;  // VGR_HAS_FLOAT_ATOMIC_ADD
    bool int64_atomics = false;     // VGR_HAS_INT64_ATOMICS
    size_t max_work_group = 0;      // VGR_MAX_WORK_GROUP
    unsigned long long local_mem_bytes = 0;  // VGR_LOCAL_MEM_BYTES
    bool local_mem_dedicated = false;        // VGR_LOCAL_MEM_DEDICATED (false: emulated in global memory, CPU)
    // rusticl on llvmpipe (Mesa 22.3) reports CL_KERNEL_WORK_GROUP_SIZE = 32 for every kernel yet runs
    // work-groups up to the device maximum correctly (checked with barriers and __local memory): trust the
    // device limit there. See docs/devices.md.
    bool kernel_wg_size_underreported = false;
    // rusticl (Mesa 22.3.6) reports CL_KERNEL_LOCAL_MEM_SIZE as twice the __local bytes a kernel declares
    // (a 4 KiB array reads 8192) and launches kernels whose real use fits: halve it for the launch check.
    bool kernel_local_mem_doubled = false;
    std::string implementation;              // VGR_IMPL_<NAME> defined
};

struct CacheStats {
    int memory_hits = 0;
    int disk_hits = 0;
    int source_builds = 0;
    int disk_writes = 0;
    int corrupt_entries = 0;  // disk entries rejected (bad header/checksum or binary refused) and rebuilt
};

// Kernel timing collected from profiling events.
// Kernel timing collected from profiling events, per stage (set_stage) and kernel name.
struct KernelTiming {
    std::string stage;
    std::string name;
    int launches = 0;
    double total_ms = 0;
};

class Runtime;

// One kernel of a built program, with the work-group limits the driver reports for it. Move-only: the
// OpenCL kernel object holds the arguments set on it, and this object tracks them (check_buffers), so a copy
// would share the first without the second.
class Kernel {
public:
    Kernel() = default;
    Kernel(const Kernel&) = delete;
    Kernel& operator=(const Kernel&) = delete;
    Kernel(Kernel&&) = default;
    Kernel& operator=(Kernel&&) = default;
    const std::string& name() const { return name_; }
    cl_kernel get() const { return k_.get(); }
    size_t max_work_group() const { return max_wg_; }
    unsigned long long local_mem_bytes() const;  // static + currently set dynamic __local

    template <typename... Args> Kernel& args(const Args&... a) {
        cl_uint i = 0;
        (set_arg(i++, a), ...);
        return *this;
    }

private:
    friend class Runtime;
    template <typename T> void set_arg(cl_uint i, const Buffer<T>& b) {
        cl_mem m = b.mem();
        set_raw(i, sizeof(cl_mem), &m);
        track_buffer(i, m ? b.life() : std::weak_ptr<const void>(), b.name());
    }
    void set_arg(cl_uint i, const Local& l) {
        set_raw(i, l.bytes, nullptr);
        dynamic_local_[i] = l.bytes;
        track_buffer(i, {}, {});
    }
    template <typename T> void set_arg(cl_uint i, const T& v) {
        static_assert(std::is_trivially_copyable<T>::value, "kernel scalar arguments must be trivially copyable");
        set_raw(i, sizeof(T), &v);
        track_buffer(i, {}, {});
    }
    void set_raw(cl_uint i, size_t size, const void* value);
    // Remembers the buffer set as argument i (an empty token: none), for check_buffers().
    void track_buffer(cl_uint i, std::weak_ptr<const void> life, const std::string& name);
    // Throws LaunchError when a buffer argument was released after it was set.
    void check_buffers() const;

    struct BufferArg {
        std::weak_ptr<const void> life;
        std::string name;
        bool set = false;
    };

    Handle<cl_kernel> k_;
    std::string name_;
    std::string device_;
    size_t max_wg_ = 0;
    unsigned long long static_local_ = 0;
    std::map<cl_uint, size_t> dynamic_local_;  // __local arguments set so far
    std::vector<BufferArg> buffer_args_;        // [argument index] the buffers set so far
};

// An N-dimensional launch size.
struct Range {
    size_t dims = 1;
    size_t v[3] = {1, 1, 1};
    Range(size_t x) : dims(1), v{x, 1, 1} {}
    Range(size_t x, size_t y) : dims(2), v{x, y, 1} {}
    Range(size_t x, size_t y, size_t z) : dims(3), v{x, y, z} {}
    size_t total() const { return v[0] * v[1] * v[2]; }
};

// Rounds n up to a multiple of m.
inline size_t round_up(size_t n, size_t m) { return (n + m - 1) / m * m; }

class Runtime {
public:
    explicit Runtime(const DeviceInfo& device, RuntimeOptions options = {});
    // Selects a device with select_device(selector).
    explicit Runtime(const std::string& selector, RuntimeOptions options = {});
    ~Runtime();
    Runtime(const Runtime&) = delete;
    Runtime& operator=(const Runtime&) = delete;

    const DeviceInfo& device() const { return device_; }
    const DeviceQuirks& quirks() const { return quirks_; }
    cl_context context() const { return context_.get(); }
    cl_command_queue queue() const { return queue_.get(); }
    const RuntimeOptions& options() const { return options_; }

    // --- programs -------------------------------------------------------------------------------
    // The options every program is built with on this device (one place): standard, quirk defines,
    // user extras.
    std::string build_options(const std::string& extra = {}) const;
    // Builds (or fetches from cache) the program kernels/<file> with build_options(extra).
    cl_program program(const std::string& file, const std::string& extra = {});
    // Builds a program from a given source text (tests, generated code). `label` names it in errors.
    cl_program program_from_source(const std::string& label, const std::string& source, const std::string& extra = {});
    Kernel kernel(const std::string& file, const std::string& name, const std::string& extra = {});
    Kernel kernel(cl_program program, const std::string& name);
    const KernelSources& sources() const { return sources_; }
    void set_sources(KernelSources s);
    const CacheStats& cache_stats() const { return stats_; }
    std::string cache_dir() const;

    // --- buffers --------------------------------------------------------------------------------
    template <typename T> Buffer<T> alloc(size_t count, const std::string& name) {
        return Buffer<T>(alloc_raw(count * sizeof(T), name), count, name);
    }
    template <typename T> Buffer<T> upload(const std::vector<T>& host, const std::string& name) {
        auto b = alloc<T>(host.size(), name);
        write(b, host);
        return b;
    }
    template <typename T> void write(Buffer<T>& b, const std::vector<T>& host, size_t offset = 0) {
        check_size(b.name(), b.size(), offset + host.size());
        write_raw(b.mem(), offset * sizeof(T), host.size() * sizeof(T), host.data(), b.name());
    }
    template <typename T> void write(Buffer<T>& b, const T* host, size_t count, size_t offset = 0) {
        check_size(b.name(), b.size(), offset + count);
        write_raw(b.mem(), offset * sizeof(T), count * sizeof(T), host, b.name());
    }
    // Non-blocking write: returns at once; `host` must stay unchanged until the returned event completes
    // (wait on it before touching the memory again). Not counted as a host wait.
    template <typename T> Handle<cl_event> write_async(Buffer<T>& b, const T* host, size_t count, size_t offset = 0) {
        check_size(b.name(), b.size(), offset + count);
        return write_async_raw(b.mem(), offset * sizeof(T), count * sizeof(T), host, b.name());
    }
    template <typename T> std::vector<T> read(const Buffer<T>& b, size_t count = SIZE_MAX, size_t offset = 0) {
        if (count == SIZE_MAX) count = b.size() - offset;
        check_size(b.name(), b.size(), offset + count);
        std::vector<T> out(count);
        read_raw(b.mem(), offset * sizeof(T), count * sizeof(T), out.data(), b.name());
        return out;
    }
    template <typename T> void fill(Buffer<T>& b, T value, size_t count = SIZE_MAX, size_t offset = 0) {
        if (count == SIZE_MAX) count = b.size() - offset;
        check_size(b.name(), b.size(), offset + count);
        fill_raw(b.mem(), &value, sizeof(T), offset * sizeof(T), count * sizeof(T), b.name());
    }
    template <typename T> void copy(const Buffer<T>& src, Buffer<T>& dst, size_t count, size_t src_off = 0,
                                    size_t dst_off = 0) {
        check_size(src.name(), src.size(), src_off + count);
        check_size(dst.name(), dst.size(), dst_off + count);
        copy_raw(src.mem(), dst.mem(), src_off * sizeof(T), dst_off * sizeof(T), count * sizeof(T), dst.name());
    }
    // Bytes of device buffers currently alive that this runtime allocated (for memory reports).
    long long allocated_bytes() const { return live_bytes_->load(); }

    // --- launches -------------------------------------------------------------------------------
    // Checks the sizes against the device and kernel limits (LaunchError naming the kernel and the
    // numbers), then enqueues. A global size of 0 in any dimension is a no-op. `local` of 0 lets the
    // driver choose.
    void launch(const Kernel& k, const Range& global, const Range& local);
    void launch(const Kernel& k, const Range& global);
    void finish();
    void flush();

    // Profiling: per-(stage, kernel) totals since the last reset (needs options.profiling).
    std::vector<KernelTiming> kernel_timings();
    void reset_timings();
    // The stage later launches are recorded under (a label for reports; "" by default). StageScope sets it
    // for a block and puts the previous one back.
    void set_stage(const std::string& stage);
    const std::string& stage() const { return stage_; }
    // With options.stage_timing: wall time per stage since the last reset (the queue finished at every
    // stage change, so it includes launch overhead and host work; "" is time outside any stage).
    struct StageWall {
        std::string stage;
        int entries = 0;
        double total_ms = 0;
    };
    std::vector<StageWall> stage_walls() const;
    // Calls since construction that made the host wait for everything queued before them: blocking reads
    // and writes and finish(). (Waits on the event of an earlier non-blocking read, such as the loss values
    // or the engine's intersection count of the previous render, are not counted: they keep the host at most
    // a step ahead, they do not drain the queue.) A training step in steady state makes none.
    long long host_waits() const { return host_waits_; }

private:
    Handle<cl_mem> alloc_raw(size_t bytes, const std::string& name);
    void write_raw(cl_mem m, size_t off, size_t bytes, const void* src, const std::string& name);
    void read_raw(cl_mem m, size_t off, size_t bytes, void* dst, const std::string& name);
    Handle<cl_event> write_async_raw(cl_mem m, size_t off, size_t bytes, const void* src, const std::string& name);
    void fill_raw(cl_mem m, const void* pattern, size_t psize, size_t off, size_t bytes, const std::string& name);
    void copy_raw(cl_mem s, cl_mem d, size_t so, size_t dof, size_t bytes, const std::string& name);
    void check_size(const std::string& name, size_t have, size_t need) const;
    cl_program build(const std::string& label, const std::string& source, const std::string& options);

    DeviceInfo device_;
    RuntimeOptions options_;
    DeviceQuirks quirks_;
    KernelSources sources_;
    Handle<cl_context> context_;
    Handle<cl_command_queue> queue_;
    std::map<std::string, Handle<cl_program>> programs_;  // key: hash of device, source, options
    struct Recorded {
        std::string stage, name;
        Handle<cl_event> event;
    };
    std::vector<Recorded> events_;
    std::string stage_;
    std::vector<StageWall> stage_walls_;
    double stage_started_ms_ = 0;
    long long host_waits_ = 0;
    CacheStats stats_;
    std::shared_ptr<std::atomic<long long>> live_bytes_ = std::make_shared<std::atomic<long long>>(0);
};

// Sets the runtime's stage for the lifetime of the scope.
class StageScope {
public:
    StageScope(Runtime& rt, const std::string& stage) : rt_(rt), previous_(rt.stage()) { rt.set_stage(stage); }
    ~StageScope() { rt_.set_stage(previous_); }
    StageScope(const StageScope&) = delete;
    StageScope& operator=(const StageScope&) = delete;

private:
    Runtime& rt_;
    std::string previous_;
};

// 128-bit FNV-1a-style hash as 32 hex digits (stable across platforms; used for cache keys).
std::string stable_hash(const std::string& data);

}  // namespace vgr
