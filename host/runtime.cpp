// Owns: Runtime's implementation — context/queue creation, quirk detection, program build with the
// in-memory and on-disk binary caches, buffer I/O, checked launches and profiling.
#include "host/runtime.hpp"

#include <algorithm>
#include <chrono>
#include <cctype>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <unistd.h>

#include "host/quiet_stderr.hpp"

namespace vgr {
namespace fs = std::filesystem;

namespace {

constexpr char kCacheMagic[8] = {'V', 'G', 'R', 'C', 'L', 'B', '0', '1'};

bool env_flag(const char* name) {
    const char* v = std::getenv(name);
    return v && *v && std::string(v) != "0";
}

uint64_t fnv1a(const std::string& s, uint64_t h) {
    for (unsigned char c : s) {
        h ^= c;
        h *= 1099511628211ull;
    }
    return h;
}

std::string build_log(cl_program p, cl_device_id d) {
    size_t n = 0;
    clGetProgramBuildInfo(p, d, CL_PROGRAM_BUILD_LOG, 0, nullptr, &n);
    std::string log(n, '\0');
    if (n) clGetProgramBuildInfo(p, d, CL_PROGRAM_BUILD_LOG, n, log.data(), nullptr);
    while (!log.empty() && (log.back() == '\0' || log.back() == '\n')) log.pop_back();
    return log.empty() ? std::string("(the driver gave no build log)") : log;
}

std::vector<unsigned char> program_binary(cl_program p) {
    size_t size = 0;
    if (clGetProgramInfo(p, CL_PROGRAM_BINARY_SIZES, sizeof(size), &size, nullptr) != CL_SUCCESS || size == 0)
        return {};
    std::vector<unsigned char> bin(size);
    unsigned char* ptr = bin.data();
    if (clGetProgramInfo(p, CL_PROGRAM_BINARIES, sizeof(ptr), &ptr, nullptr) != CL_SUCCESS) return {};
    return bin;
}

void CL_CALLBACK on_mem_release(cl_mem, void* user) {
    auto* p = static_cast<std::pair<std::shared_ptr<std::atomic<long long>>, long long>*>(user);
    p->first->fetch_sub(p->second);
    delete p;
}

}  // namespace

std::string stable_hash(const std::string& data) {
    char buf[40];
    std::snprintf(buf, sizeof buf, "%016llx%016llx", (unsigned long long)fnv1a(data, 14695981039346656037ull),
                  (unsigned long long)fnv1a(data, 0x9e3779b97f4a7c15ull));
    return buf;
}

// ---------------------------------------------------------------------------------------------------
unsigned long long Kernel::local_mem_bytes() const {
    // Drivers differ on whether CL_KERNEL_LOCAL_MEM_SIZE counts __local arguments (PoCL and rusticl do
    // not), so count the static part from the driver before any argument is set and add ours.
    unsigned long long dyn = 0;
    for (const auto& [i, b] : dynamic_local_) dyn += b;
    return static_local_ + dyn;
}

void Kernel::set_raw(cl_uint i, size_t size, const void* value) {
    cl_int err = clSetKernelArg(k_.get(), i, size, value);
    if (err != CL_SUCCESS) throw ClError("clSetKernelArg(" + name_ + ", arg " + std::to_string(i) + ")", err, device_);
}

void Kernel::track_buffer(cl_uint i, std::weak_ptr<const void> life, const std::string& name) {
    const bool set = !life.expired();
    if (!set && i >= buffer_args_.size()) return;
    if (i >= buffer_args_.size()) buffer_args_.resize(i + 1);
    BufferArg& a = buffer_args_[i];
    a.set = set;
    if (set) {
        a.life = std::move(life);
        if (a.name != name) a.name = name;
    } else {
        a.life.reset();
    }
}

void Kernel::check_buffers() const {
    for (size_t i = 0; i < buffer_args_.size(); ++i)
        if (buffer_args_[i].set && buffer_args_[i].life.expired())
            throw LaunchError("kernel " + name_ + ": argument " + std::to_string(i) + " (buffer '" + buffer_args_[i].name +
                              "') was released after it was set; set the kernel's arguments again before launching it");
}

// ---------------------------------------------------------------------------------------------------
Runtime::Runtime(const std::string& selector, RuntimeOptions options)
    : Runtime(select_device(selector), std::move(options)) {}

Runtime::Runtime(const DeviceInfo& device, RuntimeOptions options)
    : device_(device), options_(std::move(options)), sources_(KernelSources::from_environment()) {
    if (env_flag("VGR_DEBUG_SYNC")) options_.sync_each_launch = true;
    if (env_flag("VGR_NO_DISK_CACHE")) options_.disk_cache = false;
    if (env_flag("VGR_PROFILE")) options_.profiling = true;

    quirks_.float_atomic_add = device_.float_atomic_add;
    quirks_.int64_atomics = device_.int64_atomics;
    quirks_.max_work_group = device_.max_work_group_size;
    quirks_.local_mem_bytes = device_.local_mem_bytes;
    quirks_.local_mem_dedicated = device_.local_mem_is_dedicated;
    quirks_.implementation = device_.implementation();
    quirks_.kernel_wg_size_underreported = quirks_.implementation == "rusticl" && device_.type == "cpu";
    quirks_.kernel_local_mem_doubled = quirks_.implementation == "rusticl";

    cl_int err = CL_SUCCESS;
    cl_context_properties props[] = {CL_CONTEXT_PLATFORM, (cl_context_properties)device_.platform, 0};
    context_ = Handle<cl_context>(clCreateContext(props, 1, &device_.device, nullptr, nullptr, &err));
    check_cl(err, "clCreateContext", device_.label());
    // clCreateCommandQueue is deprecated in 2.0+ but is the one call every 1.2 driver has.
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wdeprecated-declarations"
    queue_ = Handle<cl_command_queue>(clCreateCommandQueue(
        context_.get(), device_.device, options_.profiling ? CL_QUEUE_PROFILING_ENABLE : 0, &err));
#pragma GCC diagnostic pop
    check_cl(err, "clCreateCommandQueue", device_.label());
}

Runtime::~Runtime() {
    if (queue_) clFinish(queue_.get());
}

void Runtime::set_sources(KernelSources s) { sources_ = std::move(s); }

std::string Runtime::build_options(const std::string& extra) const {
    // OpenCL C 1.2 everywhere, except that native float atomics (cl_ext_float_atomics) need 3.0.
    std::string o = (quirks_.float_atomic_add && device_.opencl_c_major >= 3) ? "-cl-std=CL3.0" : "-cl-std=CL1.2";
    o += " -DVGR_HAS_FLOAT_ATOMIC_ADD=" + std::to_string(quirks_.float_atomic_add ? 1 : 0);
    o += " -DVGR_HAS_INT64_ATOMICS=" + std::to_string(quirks_.int64_atomics ? 1 : 0);
    o += " -DVGR_MAX_WORK_GROUP=" + std::to_string(quirks_.max_work_group);
    o += " -DVGR_LOCAL_MEM_BYTES=" + std::to_string(quirks_.local_mem_bytes);
    o += " -DVGR_LOCAL_MEM_DEDICATED=" + std::to_string(quirks_.local_mem_dedicated ? 1 : 0);
    std::string impl;
    for (char c : quirks_.implementation) impl += std::isalnum(static_cast<unsigned char>(c)) ? (char)std::toupper(c) : '_';
    o += " -DVGR_IMPL_" + impl + "=1";
    if (!options_.extra_build_options.empty()) o += " " + options_.extra_build_options;
    if (!extra.empty()) o += " " + extra;
    return o;
}

std::string Runtime::cache_dir() const {
    if (!options_.cache_dir.empty()) return options_.cache_dir;
    if (const char* d = std::getenv("VGR_CACHE_DIR"); d && *d) return d;
    if (const char* x = std::getenv("XDG_CACHE_HOME"); x && *x) return std::string(x) + "/vgr";
    if (const char* h = std::getenv("HOME"); h && *h) return std::string(h) + "/.cache/vgr";
    return "/tmp/vgr-cache";
}

cl_program Runtime::program(const std::string& file, const std::string& extra) {
    return program_from_source(file, sources_.resolve(file), extra);
}

cl_program Runtime::program_from_source(const std::string& label, const std::string& source,
                                        const std::string& extra) {
    const std::string options = build_options(extra);
    const std::string key = stable_hash(device_.platform_name + "\n" + device_.name + "\n" + device_.driver_version +
                                        "\n" + options + "\n" + source);
    auto it = programs_.find(key);
    if (it != programs_.end()) {
        ++stats_.memory_hits;
        return it->second.get();
    }
    cl_program built = nullptr;
    const fs::path path = fs::path(cache_dir()) / (key + ".clbin");
    cl_int err = CL_SUCCESS;

    // 1. disk cache: header (magic, size, checksum), then the driver's binary.
    if (options_.disk_cache) {
        std::ifstream in(path, std::ios::binary);
        if (in) {
            bool ok = false;
            char magic[8];
            uint64_t size = 0, sum = 0;
            std::vector<unsigned char> bin;
            if (in.read(magic, 8) && std::equal(magic, magic + 8, kCacheMagic) &&
                in.read(reinterpret_cast<char*>(&size), 8) && in.read(reinterpret_cast<char*>(&sum), 8) &&
                size > 0 && size < (1ull << 31)) {
                bin.resize(size);
                if (in.read(reinterpret_cast<char*>(bin.data()), (std::streamsize)size) &&
                    fnv1a(std::string(bin.begin(), bin.end()), 14695981039346656037ull) == sum)
                    ok = true;
            }
            if (ok) {
                const unsigned char* ptr = bin.data();
                size_t bsize = bin.size();
                cl_int status = CL_SUCCESS;
                cl_program p =
                    clCreateProgramWithBinary(context_.get(), 1, &device_.device, &bsize, &ptr, &status, &err);
                if (err == CL_SUCCESS && status == CL_SUCCESS &&
                    clBuildProgram(p, 1, &device_.device, options.c_str(), nullptr, nullptr) == CL_SUCCESS) {
                    built = p;
                    ++stats_.disk_hits;
                } else if (p) {
                    clReleaseProgram(p);
                }
            }
            if (!built) {
                ++stats_.corrupt_entries;
                std::error_code ec;
                fs::remove(path, ec);
            }
        }
    }

    // 2. build from source.
    if (!built) {
        const char* src = source.c_str();
        size_t len = source.size();
        cl_program p = clCreateProgramWithSource(context_.get(), 1, &src, &len, &err);
        check_cl(err, "clCreateProgramWithSource(" + label + ")", device_.label());
        {
            QuietStderr quiet;  // some compilers print their diagnostics themselves; they are in the build log
            err = clBuildProgram(p, 1, &device_.device, options.c_str(), nullptr, nullptr);
        }
        if (err != CL_SUCCESS) {
            std::string log = build_log(p, device_.device);
            clReleaseProgram(p);
            if (err == CL_BUILD_PROGRAM_FAILURE || err == CL_INVALID_BUILD_OPTIONS)
                throw BuildError(label, device_.label(), options, log);
            throw ClError("clBuildProgram(" + label + ")", err, device_.label());
        }
        built = p;
        ++stats_.source_builds;
        // 3. store atomically: temp file in the same folder, then rename.
        if (options_.disk_cache) {
            auto bin = program_binary(p);
            std::error_code ec;
            fs::create_directories(path.parent_path(), ec);
            if (!bin.empty() && !ec) {
                const fs::path tmp = path.string() + ".tmp" + std::to_string(::getpid());
                {
                    std::ofstream out(tmp, std::ios::binary);
                    uint64_t size = bin.size();
                    uint64_t sum = fnv1a(std::string(bin.begin(), bin.end()), 14695981039346656037ull);
                    out.write(kCacheMagic, 8);
                    out.write(reinterpret_cast<const char*>(&size), 8);
                    out.write(reinterpret_cast<const char*>(&sum), 8);
                    out.write(reinterpret_cast<const char*>(bin.data()), (std::streamsize)bin.size());
                    out.close();
                    if (!out) fs::remove(tmp, ec);
                }
                if (fs::exists(tmp, ec)) {
                    fs::rename(tmp, path, ec);
                    if (ec) fs::remove(tmp, ec);
                    else ++stats_.disk_writes;
                }
            }
        }
    }
    programs_.emplace(key, Handle<cl_program>(built));
    return built;
}

Kernel Runtime::kernel(const std::string& file, const std::string& name, const std::string& extra) {
    return kernel(program(file, extra), name);
}

Kernel Runtime::kernel(cl_program program, const std::string& name) {
    cl_int err = CL_SUCCESS;
    Kernel k;
    k.k_ = Handle<cl_kernel>(clCreateKernel(program, name.c_str(), &err));
    check_cl(err, "clCreateKernel(" + name + ")", device_.label());
    k.name_ = name;
    k.device_ = device_.label();
    size_t wg = 0;
    clGetKernelWorkGroupInfo(k.k_.get(), device_.device, CL_KERNEL_WORK_GROUP_SIZE, sizeof(wg), &wg, nullptr);
    k.max_wg_ = (wg && !quirks_.kernel_wg_size_underreported) ? wg : device_.max_work_group_size;
    cl_ulong lm = 0;
    clGetKernelWorkGroupInfo(k.k_.get(), device_.device, CL_KERNEL_LOCAL_MEM_SIZE, sizeof(lm), &lm, nullptr);
    k.static_local_ = quirks_.kernel_local_mem_doubled ? lm / 2 : lm;
    return k;
}

// ---------------------------------------------------------------------------------------------------
Handle<cl_mem> Runtime::alloc_raw(size_t bytes, const std::string& name) {
    if (bytes > device_.max_alloc_bytes && device_.max_alloc_bytes)
        throw LaunchError("buffer '" + name + "' of " + std::to_string(bytes) + " bytes exceeds the device's maximum allocation of " +
                          std::to_string(device_.max_alloc_bytes) + " bytes on " + device_.label());
    cl_int err = CL_SUCCESS;
    // Zero-sized OpenCL buffers are invalid; keep a 4-byte placeholder so empty tensors stay bindable.
    const size_t real = bytes ? bytes : 4;
    cl_mem m = clCreateBuffer(context_.get(), CL_MEM_READ_WRITE, real, nullptr, &err);
    check_cl(err, "clCreateBuffer('" + name + "', " + std::to_string(bytes) + " bytes)", device_.label());
    live_bytes_->fetch_add((long long)real);
    auto* user = new std::pair<std::shared_ptr<std::atomic<long long>>, long long>(live_bytes_, (long long)real);
    if (clSetMemObjectDestructorCallback(m, on_mem_release, user) != CL_SUCCESS) {
        live_bytes_->fetch_sub((long long)real);
        delete user;
    }
    return Handle<cl_mem>(m);
}

void Runtime::check_size(const std::string& name, size_t have, size_t need) const {
    if (need > have)
        throw LaunchError("buffer '" + name + "' holds " + std::to_string(have) + " elements, " +
                          std::to_string(need) + " needed");
}

void Runtime::write_raw(cl_mem m, size_t off, size_t bytes, const void* src, const std::string& name) {
    if (!bytes) return;
    ++host_waits_;
    check_cl(clEnqueueWriteBuffer(queue_.get(), m, CL_TRUE, off, bytes, src, 0, nullptr, nullptr),
             "clEnqueueWriteBuffer('" + name + "')", device_.label());
}

Handle<cl_event> Runtime::write_async_raw(cl_mem m, size_t off, size_t bytes, const void* src, const std::string& name) {
    if (!bytes) return Handle<cl_event>();
    cl_event ev = nullptr;
    check_cl(clEnqueueWriteBuffer(queue_.get(), m, CL_FALSE, off, bytes, src, 0, nullptr, &ev),
             "clEnqueueWriteBuffer('" + name + "', non-blocking)", device_.label());
    return Handle<cl_event>(ev);
}

void Runtime::read_raw(cl_mem m, size_t off, size_t bytes, void* dst, const std::string& name) {
    if (!bytes) return;
    ++host_waits_;
    check_cl(clEnqueueReadBuffer(queue_.get(), m, CL_TRUE, off, bytes, dst, 0, nullptr, nullptr),
             "clEnqueueReadBuffer('" + name + "')", device_.label());
}

void Runtime::fill_raw(cl_mem m, const void* pattern, size_t psize, size_t off, size_t bytes, const std::string& name) {
    if (!bytes) return;
    check_cl(clEnqueueFillBuffer(queue_.get(), m, pattern, psize, off, bytes, 0, nullptr, nullptr),
             "clEnqueueFillBuffer('" + name + "')", device_.label());
    if (options_.sync_each_launch) check_cl(clFinish(queue_.get()), "clFinish after fill of '" + name + "'", device_.label());
}

void Runtime::copy_raw(cl_mem s, cl_mem d, size_t so, size_t dof, size_t bytes, const std::string& name) {
    if (!bytes) return;
    check_cl(clEnqueueCopyBuffer(queue_.get(), s, d, so, dof, bytes, 0, nullptr, nullptr),
             "clEnqueueCopyBuffer(to '" + name + "')", device_.label());
}

void Runtime::launch(const Kernel& k, const Range& global) { launch(k, global, Range(0)); }

void Runtime::launch(const Kernel& k, const Range& global, const Range& local) {
    if (!k.get()) throw LaunchError("launch of an empty kernel object");
    for (size_t i = 0; i < global.dims; ++i)
        if (global.v[i] == 0) return;
    k.check_buffers();
    const bool auto_local = local.v[0] == 0;
    if (!auto_local) {
        if (local.dims != global.dims)
            throw LaunchError("kernel " + k.name() + ": local range has " + std::to_string(local.dims) +
                              " dimensions, global " + std::to_string(global.dims));
        const size_t wg = local.total();
        const size_t limit = std::min(k.max_work_group(), device_.max_work_group_size);
        if (wg > limit)
            throw LaunchError("kernel " + k.name() + ": work-group of " + std::to_string(wg) +
                              " work-items exceeds the limit of " + std::to_string(limit) + " on " + device_.label());
        for (size_t i = 0; i < local.dims; ++i) {
            if (local.v[i] > device_.max_work_item_sizes[i])
                throw LaunchError("kernel " + k.name() + ": local size " + std::to_string(local.v[i]) + " in dimension " +
                                  std::to_string(i) + " exceeds " + std::to_string(device_.max_work_item_sizes[i]));
            if (global.v[i] % local.v[i] != 0)
                throw LaunchError("kernel " + k.name() + ": global size " + std::to_string(global.v[i]) +
                                  " is not a multiple of local size " + std::to_string(local.v[i]) + " in dimension " +
                                  std::to_string(i));
        }
        const auto lmem = k.local_mem_bytes();
        if (lmem > device_.local_mem_bytes)
            throw LaunchError("kernel " + k.name() + ": needs " + std::to_string(lmem) + " bytes of local memory, " +
                              device_.label() + " has " + std::to_string(device_.local_mem_bytes));
    }
    cl_event ev = nullptr;
    cl_int err = clEnqueueNDRangeKernel(queue_.get(), k.get(), (cl_uint)global.dims, nullptr, global.v,
                                        auto_local ? nullptr : local.v, 0, nullptr,
                                        options_.profiling ? &ev : nullptr);
    check_cl(err, "clEnqueueNDRangeKernel(" + k.name() + ")", device_.label());
    if (ev) events_.push_back(Recorded{stage_, k.name(), Handle<cl_event>(ev)});
    if (options_.sync_each_launch) check_cl(clFinish(queue_.get()), "kernel " + k.name() + " (clFinish)", device_.label());
}

namespace {
double wall_ms() {
    return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now().time_since_epoch()).count();
}
}  // namespace

void Runtime::finish() {
    ++host_waits_;
    check_cl(clFinish(queue_.get()), "clFinish", device_.label());
}
void Runtime::flush() { check_cl(clFlush(queue_.get()), "clFlush", device_.label()); }

std::vector<KernelTiming> Runtime::kernel_timings() {
    finish();
    std::vector<KernelTiming> out;
    for (auto& r : events_) {
        cl_ulong t0 = 0, t1 = 0;
        if (clGetEventProfilingInfo(r.event.get(), CL_PROFILING_COMMAND_START, sizeof(t0), &t0, nullptr) != CL_SUCCESS ||
            clGetEventProfilingInfo(r.event.get(), CL_PROFILING_COMMAND_END, sizeof(t1), &t1, nullptr) != CL_SUCCESS)
            continue;
        auto it = std::find_if(out.begin(), out.end(),
                               [&](const KernelTiming& t) { return t.name == r.name && t.stage == r.stage; });
        if (it == out.end()) it = out.insert(out.end(), KernelTiming{r.stage, r.name, 0, 0.0});
        it->launches++;
        it->total_ms += (t1 > t0 ? (double)(t1 - t0) : 0.0) * 1e-6;
    }
    return out;
}

void Runtime::reset_timings() {
    events_.clear();
    stage_walls_.clear();
    stage_started_ms_ = wall_ms();
}

void Runtime::set_stage(const std::string& stage) {
    if (options_.stage_timing && stage != stage_) {
        finish();
        const double now = wall_ms();
        auto it = std::find_if(stage_walls_.begin(), stage_walls_.end(), [&](const StageWall& w) { return w.stage == stage_; });
        if (it == stage_walls_.end()) it = stage_walls_.insert(stage_walls_.end(), StageWall{stage_, 0, 0.0});
        it->entries++;
        it->total_ms += now - stage_started_ms_;
        stage_started_ms_ = now;
    }
    stage_ = stage;
}

std::vector<Runtime::StageWall> Runtime::stage_walls() const { return stage_walls_; }

}  // namespace vgr
