// Owns: the OpenCL C sources vgr runs — embedded in the binary at build time from kernels/, or read from
// $VGR_KERNEL_DIR when set (for kernel development without rebuilding) — and #include resolution.
#pragma once

#include <map>
#include <string>
#include <vector>

namespace vgr {

class KernelSources {
public:
    // Embedded sources, or those under $VGR_KERNEL_DIR when it is set.
    static KernelSources from_environment();
    static KernelSources embedded();
    static KernelSources from_directory(const std::string& dir);
    // For tests: a source set given in memory.
    explicit KernelSources(std::map<std::string, std::string> files, std::string origin = "memory");

    // The file with every `#include "x"` replaced by kernels/x (each file once). Throws InputError when a
    // file is missing.
    std::string resolve(const std::string& path) const;
    bool contains(const std::string& path) const { return files_.count(path) != 0; }
    // Every program file (*.cl), sorted.
    std::vector<std::string> programs() const;
    const std::string& origin() const { return origin_; }

private:
    void resolve_into(const std::string& path, std::string& out, std::vector<std::string>& seen, int depth) const;
    std::map<std::string, std::string> files_;
    std::string origin_;
};

}  // namespace vgr
