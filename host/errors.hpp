// The one exception hierarchy of vgr. Owns: Error and its subclasses; the CLI turns any of them into one
// line on stderr and a non-zero exit code. Destructors never throw; everything else reports through these.
#pragma once

#include <stdexcept>
#include <string>

namespace vgr {

// Base of every error vgr throws on purpose.
class Error : public std::runtime_error {
public:
    explicit Error(const std::string& what) : std::runtime_error(what) {}
};

// Bad user input: a wrong option, an unreadable file, a malformed prior.
class InputError : public Error {
public:
    using Error::Error;
};

// No device matches the selector (the message lists what exists).
class DeviceSelectionError : public Error {
public:
    using Error::Error;
};

// A failing OpenCL call: the call's name, its error code and the device.
class ClError : public Error {
public:
    ClError(const std::string& call, int code, const std::string& device);
    int code() const { return code_; }

private:
    int code_;
};

// A program that does not build: device, options and the full build log.
class BuildError : public Error {
public:
    BuildError(const std::string& program, const std::string& device, const std::string& options,
               const std::string& log);
    const std::string& log() const { return log_; }
    const std::string& options() const { return options_; }

private:
    std::string options_;
    std::string log_;
};

// A launch that would exceed the device's limits, or mismatched shapes, caught before enqueueing.
class LaunchError : public Error {
public:
    using Error::Error;
};

// A computation met non-finite numbers (NaN or Inf) and stopped; the message says where and what was kept.
class NumericalError : public Error {
public:
    using Error::Error;
};

// A command stopped by SIGINT or SIGTERM (host/interrupt.hpp) or by a caller's stop request: the message is
// the one line the CLI prints (what was kept, how to go on); signal() is the signal's number, 0 for a stop
// request. The CLI exits with 128 + signal().
class Interrupted : public Error {
public:
    Interrupted(const std::string& what, int signal) : Error(what), signal_(signal) {}
    int signal() const { return signal_; }

private:
    int signal_;
};

// Human name of an OpenCL error code ("CL_OUT_OF_RESOURCES").
const char* cl_error_name(int code);

}  // namespace vgr
