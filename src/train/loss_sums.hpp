// Owns: LossSums, the one read-back of the trainer's scalar results: device-side copies of several small
// buffers (loss terms) into one staging buffer, then one non-blocking read the trainer waits on later.
#pragma once

#include <vector>

#include "host/runtime.hpp"

namespace vgr {

class LossSums {
public:
    explicit LossSums(Runtime& rt, size_t capacity = 64);
    ~LossSums();
    LossSums(const LossSums&) = delete;
    LossSums& operator=(const LossSums&) = delete;

    // Enqueues a copy of src[offset .. offset+count) into the staging buffer (no wait); returns the position
    // of these values in the vector read() / wait() return.
    size_t gather(const Buffer<float>& src, size_t count = SIZE_MAX, size_t offset = 0);
    // Enqueues one non-blocking read of everything gathered since the last start_read (waiting first for a
    // read still in flight) and flushes the queue. Later gathers start again at position 0.
    void start_read();
    // Waits for the read started last and returns its values (empty when none was started).
    std::vector<float> wait();
    // start_read() then wait(): one blocking read.
    std::vector<float> read();
    size_t pending() const { return used_; }  // values gathered and not yet read

private:
    Runtime& rt_;
    Buffer<float> staging_;   // [capacity]
    size_t used_ = 0;
    std::vector<float> host_;
    size_t in_flight_ = 0;    // values the pending read brings
    cl_event event_ = nullptr;
};

}  // namespace vgr
