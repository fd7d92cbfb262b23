// Owns: the implementation of LossSums (device copies into one staging buffer, one non-blocking
// clEnqueueReadBuffer, an event to wait on).
#include "train/loss_sums.hpp"

namespace vgr {

LossSums::LossSums(Runtime& rt, size_t capacity) : rt_(rt) {
    if (capacity == 0) throw InputError("LossSums: capacity 0");
    staging_ = rt.alloc<float>(capacity, "loss_sums.staging");
    host_.resize(capacity);
}

LossSums::~LossSums() {
    if (event_) {
        clWaitForEvents(1, &event_);
        clReleaseEvent(event_);
    }
}

size_t LossSums::gather(const Buffer<float>& src, size_t count, size_t offset) {
    if (count == SIZE_MAX) count = src.size() > offset ? src.size() - offset : 0;
    if (used_ + count > staging_.size())
        throw LaunchError("LossSums: gathering " + std::to_string(count) + " values of '" + src.name() + "' after " +
                          std::to_string(used_) + " exceeds the capacity of " + std::to_string(staging_.size()));
    const size_t at = used_;
    if (count) rt_.copy(src, staging_, count, offset, at);
    used_ += count;
    return at;
}

void LossSums::start_read() {
    if (event_) wait();
    in_flight_ = used_;
    used_ = 0;
    if (in_flight_ == 0) return;
    cl_event ev = nullptr;
    check_cl(clEnqueueReadBuffer(rt_.queue(), staging_.mem(), CL_FALSE, 0, in_flight_ * sizeof(float), host_.data(), 0,
                                 nullptr, &ev),
             "clEnqueueReadBuffer(" + staging_.name() + ")", rt_.device().label());
    event_ = ev;
    rt_.flush();
}

std::vector<float> LossSums::wait() {
    if (!event_) return {};
    const cl_int err = clWaitForEvents(1, &event_);
    clReleaseEvent(event_);
    event_ = nullptr;
    check_cl(err, "clWaitForEvents(" + staging_.name() + ")", rt_.device().label());
    std::vector<float> out(host_.begin(), host_.begin() + (long)in_flight_);
    in_flight_ = 0;
    return out;
}

std::vector<float> LossSums::read() {
    start_read();
    return wait();
}

}  // namespace vgr
