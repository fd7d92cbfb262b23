// Owns: loading kernel sources (embedded table or $VGR_KERNEL_DIR) and inlining their #include lines.
#include "host/kernel_sources.hpp"

#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "host/errors.hpp"

namespace vgr {

// Generated at build time from kernels/ (see cmake/embed_kernels.cmake).
const std::map<std::string, std::string>& embedded_kernel_files();

KernelSources::KernelSources(std::map<std::string, std::string> files, std::string origin)
    : files_(std::move(files)), origin_(std::move(origin)) {}

KernelSources KernelSources::embedded() { return KernelSources(embedded_kernel_files(), "embedded"); }

KernelSources KernelSources::from_directory(const std::string& dir) {
    namespace fs = std::filesystem;
    std::error_code ec;
    if (!fs::is_directory(dir, ec)) throw InputError("VGR_KERNEL_DIR '" + dir + "' is not a directory");
    std::map<std::string, std::string> files;
    for (const auto& e : fs::recursive_directory_iterator(dir)) {
        if (!e.is_regular_file()) continue;
        const auto ext = e.path().extension().string();
        if (ext != ".cl" && ext != ".h") continue;
        std::ifstream in(e.path(), std::ios::binary);
        std::ostringstream ss;
        ss << in.rdbuf();
        files[fs::relative(e.path(), dir).generic_string()] = ss.str();
    }
    return KernelSources(std::move(files), dir);
}

KernelSources KernelSources::from_environment() {
    const char* dir = std::getenv("VGR_KERNEL_DIR");
    if (dir && *dir) return from_directory(dir);
    return embedded();
}

std::vector<std::string> KernelSources::programs() const {
    std::vector<std::string> out;
    for (const auto& [path, text] : files_)
        if (path.size() > 3 && path.compare(path.size() - 3, 3, ".cl") == 0) out.push_back(path);
    return out;
}

std::string KernelSources::resolve(const std::string& path) const {
    std::string out;
    std::vector<std::string> seen;
    resolve_into(path, out, seen, 0);
    return out;
}

void KernelSources::resolve_into(const std::string& path, std::string& out, std::vector<std::string>& seen,
                                 int depth) const {
    if (std::find(seen.begin(), seen.end(), path) != seen.end()) return;
    if (depth > 16) throw InputError("kernel include depth exceeds 16 at '" + path + "'");
    auto it = files_.find(path);
    if (it == files_.end()) throw InputError("kernel source '" + path + "' not found in " + origin_);
    seen.push_back(path);
    std::istringstream in(it->second);
    std::string line;
    int lineno = 0;
    out += "#line 1 \"" + path + "\"\n";
    while (std::getline(in, line)) {
        ++lineno;
        const auto p = line.find_first_not_of(" \t");
        if (p != std::string::npos && line.compare(p, 8, "#include") == 0) {
            const auto q1 = line.find('"', p);
            const auto q2 = q1 == std::string::npos ? q1 : line.find('"', q1 + 1);
            if (q2 == std::string::npos) throw InputError("bad #include in " + path + ":" + std::to_string(lineno));
            resolve_into(line.substr(q1 + 1, q2 - q1 - 1), out, seen, depth + 1);
            out += "#line " + std::to_string(lineno + 1) + " \"" + path + "\"\n";
            continue;
        }
        out += line;
        out += '\n';
    }
}

}  // namespace vgr
