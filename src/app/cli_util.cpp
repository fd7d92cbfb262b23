// Owns: the helpers of cli_util.hpp.
#include "app/cli_util.hpp"

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <algorithm>
#include <filesystem>
#include <fstream>
#include <unistd.h>

#include "host/errors.hpp"
#include "io/atomic_file.hpp"

namespace vgr::app {

void parse_size(const std::string& text, const std::string& option, int& w, int& h) {
    char tail = 0;
    if (std::sscanf(text.c_str(), "%dx%d%c", &w, &h, &tail) != 2 || w <= 0 || h <= 0 || w > 16384 || h > 16384)
        throw InputError(option + " '" + text + "' is not a size WxH with 1 <= W, H <= 16384");
}

std::vector<double> parse_times(const std::string& text, const std::string& option, int frames) {
    std::vector<double> out;
    if (frames <= 0) throw InputError(option + ": the model has no frames");
    const double last = frames - 1;
    if (text.empty()) {
        for (int t = 0; t < frames; ++t) out.push_back(t);
        return out;
    }
    std::vector<double> v;
    size_t start = 0;
    while (true) {
        const size_t colon = text.find(':', start);
        const std::string part = text.substr(start, colon == std::string::npos ? std::string::npos : colon - start);
        char* end = nullptr;
        const double x = std::strtod(part.c_str(), &end);
        if (part.empty() || end != part.c_str() + part.size() || !std::isfinite(x))
            throw InputError(option + " '" + text + "' is not A, A:B or A:B:STEP (frame numbers)");
        v.push_back(x);
        if (colon == std::string::npos) break;
        start = colon + 1;
    }
    if (v.size() > 3) throw InputError(option + " '" + text + "' is not A, A:B or A:B:STEP (frame numbers)");
    const double a = v[0], b = v.size() > 1 ? v[1] : v[0], step = v.size() > 2 ? v[2] : 1.0;
    auto outside = [&](double t) { return !(t >= 0 && t <= last); };
    if (outside(a) || outside(b))
        throw InputError(option + " '" + text + "': times must lie in the clip, 0.." + std::to_string(frames - 1));
    if (b < a) throw InputError(option + " '" + text + "': the range ends before it starts");
    if (!(step > 0)) throw InputError(option + " '" + text + "': the step must be > 0");
    const double n = std::floor((b - a) / step + 1e-9) + 1;
    if (n > 100000) throw InputError(option + " '" + text + "': more than 100000 times");
    for (int k = 0; k < (int)n; ++k) out.push_back(std::min(last, a + k * step));
    return out;
}

nlohmann::json read_json_file(const std::string& path, const std::string& option) {
    std::ifstream in(path);
    if (!in) throw InputError("cannot read " + option + " " + path);
    nlohmann::json j;
    try {
        j = nlohmann::json::parse(in);
    } catch (const std::exception&) {
        throw InputError(path + ": not valid JSON");
    }
    return j;
}

void write_file_atomic(const std::string& path, const std::string& text) { io::write_file_atomic(path, text); }

long long parse_count(const std::string& text, const std::string& option) {
    size_t used = 0;
    double v = 0;
    try {
        v = std::stod(text, &used);
    } catch (const std::exception&) {
        used = 0;
    }
    double mult = 1;
    if (used > 0 && used + 1 == text.size() && (text[used] == 'k' || text[used] == 'K')) mult = 1e3, ++used;
    else if (used > 0 && used + 1 == text.size() && text[used] == 'M') mult = 1e6, ++used;
    const double n = v * mult;
    if (used == 0 || used != text.size() || !(n >= 1) || n > 1e10 || n != std::floor(n))
        throw InputError(option + ": '" + text + "' is not a count (e.g. 10000, 250k, 1M)");
    return (long long)n;
}

}  // namespace vgr::app
