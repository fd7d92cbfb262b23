// Owns: the OpenCL C headers' configuration and Handle<T>, a reference-counted RAII owner of one cl_* object.
// Every OpenCL object vgr holds lives in a Handle; release never throws.
#pragma once

#ifndef CL_TARGET_OPENCL_VERSION
#define CL_TARGET_OPENCL_VERSION 300
#endif
#include <CL/cl.h>
#include <CL/cl_ext.h>

#include <string>
#include <utility>

#include "host/errors.hpp"

namespace vgr {

namespace detail {
template <typename T> struct HandleTraits;
template <> struct HandleTraits<cl_context> {
    static void retain(cl_context h) { clRetainContext(h); }
    static void release(cl_context h) { clReleaseContext(h); }
};
template <> struct HandleTraits<cl_command_queue> {
    static void retain(cl_command_queue h) { clRetainCommandQueue(h); }
    static void release(cl_command_queue h) { clReleaseCommandQueue(h); }
};
template <> struct HandleTraits<cl_program> {
    static void retain(cl_program h) { clRetainProgram(h); }
    static void release(cl_program h) { clReleaseProgram(h); }
};
template <> struct HandleTraits<cl_kernel> {
    static void retain(cl_kernel h) { clRetainKernel(h); }
    static void release(cl_kernel h) { clReleaseKernel(h); }
};
template <> struct HandleTraits<cl_mem> {
    static void retain(cl_mem h) { clRetainMemObject(h); }
    static void release(cl_mem h) { clReleaseMemObject(h); }
};
template <> struct HandleTraits<cl_event> {
    static void retain(cl_event h) { clRetainEvent(h); }
    static void release(cl_event h) { clReleaseEvent(h); }
};
}  // namespace detail

// Owns one reference to an OpenCL object. Copy retains, move transfers, destruction releases.
template <typename T> class Handle {
public:
    Handle() = default;
    // Takes ownership of a reference the caller already holds (as returned by clCreate*).
    explicit Handle(T h) : h_(h) {}
    Handle(const Handle& o) : h_(o.h_) {
        if (h_) detail::HandleTraits<T>::retain(h_);
    }
    Handle(Handle&& o) noexcept : h_(std::exchange(o.h_, nullptr)) {}
    Handle& operator=(Handle o) noexcept {
        std::swap(h_, o.h_);
        return *this;
    }
    ~Handle() {
        if (h_) detail::HandleTraits<T>::release(h_);
    }
    T get() const { return h_; }
    explicit operator bool() const { return h_ != nullptr; }

private:
    T h_ = nullptr;
};

// Throws ClError when an OpenCL call did not return CL_SUCCESS.
inline void check_cl(cl_int err, const std::string& call, const std::string& device = {}) {
    if (err != CL_SUCCESS) throw ClError(call, err, device);
}

}  // namespace vgr
