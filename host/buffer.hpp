// Owns: Buffer<T>, a typed, move-only device buffer sized in elements and named for error messages,
// and Local, the size of a __local kernel argument. Reads and writes go through Runtime. A buffer carries a
// life token shared with its share()s, so that a Kernel can tell at launch whether an argument set earlier
// was released since (OpenCL kernels do not keep their arguments alive; launching one then is undefined).
#pragma once

#include <cstddef>
#include <memory>
#include <string>
#include <utility>

#include "host/cl_handle.hpp"

namespace vgr {

template <typename T> class Buffer {
public:
    Buffer() = default;
    Buffer(Handle<cl_mem> mem, size_t count, std::string name)
        : mem_(std::move(mem)), count_(count), name_(std::move(name)) {
        if (mem_.get()) life_ = std::make_shared<char>(0);
    }
    Buffer(const Buffer&) = delete;
    Buffer& operator=(const Buffer&) = delete;
    Buffer(Buffer&& o) noexcept
        : mem_(std::move(o.mem_)), count_(std::exchange(o.count_, 0)), name_(std::move(o.name_)),
          life_(std::move(o.life_)) {}
    Buffer& operator=(Buffer&& o) noexcept {
        mem_ = std::move(o.mem_);
        count_ = std::exchange(o.count_, 0);
        name_ = std::move(o.name_);
        life_ = std::move(o.life_);
        return *this;
    }

    // Another Buffer on the same device memory (the OpenCL object is reference-counted): for assembling
    // argument sets (e.g. a render's inputs from a model's arrays) without copying. Keep it from outliving
    // a reallocation of the original, or it keeps the old memory alive.
    Buffer share() const {
        Buffer b;
        b.mem_ = mem_;
        b.count_ = count_;
        b.name_ = name_;
        b.life_ = life_;
        return b;
    }

    cl_mem mem() const { return mem_.get(); }
    size_t size() const { return count_; }
    size_t bytes() const { return count_ * sizeof(T); }
    bool empty() const { return count_ == 0; }
    const std::string& name() const { return name_; }
    // Expires when this buffer and all its shares are gone (empty for a buffer without memory).
    std::weak_ptr<const void> life() const { return life_; }

private:
    Handle<cl_mem> mem_;
    size_t count_ = 0;
    std::string name_;
    std::shared_ptr<const void> life_;
};

// A __local argument of `bytes` bytes.
struct Local {
    size_t bytes;
};

}  // namespace vgr
