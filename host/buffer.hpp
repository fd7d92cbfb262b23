// Owns: Buffer<T>, a typed, move-only device buffer sized in elements and named for error messages,
// and Local, the size of a __local kernel argument. Reads and writes go through Runtime.
#pragma once

#include <cstddef>
#include <string>
#include <utility>

#include "host/cl_handle.hpp"

namespace vgr {

template <typename T> class Buffer {
public:
    Buffer() = default;
    Buffer(Handle<cl_mem> mem, size_t count, std::string name)
        : mem_(std::move(mem)), count_(count), name_(std::move(name)) {}
    Buffer(const Buffer&) = delete;
    Buffer& operator=(const Buffer&) = delete;
    Buffer(Buffer&& o) noexcept
        : mem_(std::move(o.mem_)), count_(std::exchange(o.count_, 0)), name_(std::move(o.name_)) {}
    Buffer& operator=(Buffer&& o) noexcept {
        mem_ = std::move(o.mem_);
        count_ = std::exchange(o.count_, 0);
        name_ = std::move(o.name_);
        return *this;
    }

    // Another Buffer on the same device memory (the OpenCL object is reference-counted): for assembling
    // argument sets (e.g. a render's inputs from a model's arrays) without copying. Keep it from outliving
    // a reallocation of the original, or it keeps the old memory alive.
    Buffer share() const { return Buffer(mem_, count_, name_); }

    cl_mem mem() const { return mem_.get(); }
    size_t size() const { return count_; }
    size_t bytes() const { return count_ * sizeof(T); }
    bool empty() const { return count_ == 0; }
    const std::string& name() const { return name_; }

private:
    Handle<cl_mem> mem_;
    size_t count_ = 0;
    std::string name_;
};

// A __local argument of `bytes` bytes.
struct Local {
    size_t bytes;
};

}  // namespace vgr
