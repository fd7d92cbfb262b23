// Owns: the shared pieces of the benchmarks (bench_util.hpp): statistics, device JSON, side-by-side tables.
#include "bench/bench_util.hpp"

#include <algorithm>
#include <cstdio>
#include <map>
#include <sstream>

namespace vgr::bench {

Stats stats(std::vector<double> v) {
    Stats s;
    if (v.empty()) return s;
    std::sort(v.begin(), v.end());
    s.min = v.front();
    s.max = v.back();
    const size_t n = v.size();
    s.median = n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
    return s;
}

nlohmann::json to_json(const Stats& s) { return {{"min", s.min}, {"median", s.median}, {"max", s.max}}; }

nlohmann::json device_json(const Runtime& rt) {
    const auto& d = rt.device();
    return {{"name", d.name},
            {"label", d.label()},
            {"platform", d.platform_name},
            {"driver_version", d.driver_version},
            {"implementation", d.implementation()},
            {"compute_units", d.compute_units},
            {"global_mem_bytes", d.global_mem_bytes}};
}

namespace {

void collect(const nlohmann::json& j, const std::string& path, std::vector<std::pair<std::string, double>>& out) {
    if (j.is_number()) {
        out.emplace_back(path, j.get<double>());
        return;
    }
    if (j.is_object()) {
        for (const auto& [k, v] : j.items()) collect(v, path.empty() ? k : path + "." + k, out);
        return;
    }
    if (j.is_array()) {
        for (size_t i = 0; i < j.size(); ++i) {
            const auto& e = j[i];
            std::string key = std::to_string(i);
            if (e.is_object()) {
                std::string named;
                for (const char* f : {"stage", "name", "label"})
                    if (e.contains(f) && e[f].is_string()) named += (named.empty() ? "" : "/") + e[f].get<std::string>();
                for (const char* f : {"gaussians", "width", "height"})
                    if (e.contains(f) && e[f].is_number()) named += (named.empty() ? "" : "/") + std::string(f) + "=" + e[f].dump();
                if (!named.empty()) key = named;
            }
            collect(e, path + "[" + key + "]", out);
        }
    }
}

}  // namespace

std::vector<std::pair<std::string, double>> numeric_leaves(const nlohmann::json& j) {
    std::vector<std::pair<std::string, double>> out;
    collect(j, "", out);
    return out;
}

std::string side_by_side(const std::vector<nlohmann::json>& results, const std::vector<std::string>& labels,
                         bool ratios) {
    std::vector<std::string> order;
    std::vector<std::map<std::string, double>> values(results.size());
    for (size_t r = 0; r < results.size(); ++r)
        for (const auto& [k, v] : numeric_leaves(results[r])) {
            if (!values[r].count(k) && (r == 0 || std::find(order.begin(), order.end(), k) == order.end()))
                order.push_back(k);
            values[r][k] = v;
        }
    size_t kw = 4;
    for (const auto& k : order) kw = std::max(kw, k.size());
    kw = std::min<size_t>(kw, 64);
    std::ostringstream os;
    char buf[128];
    std::snprintf(buf, sizeof buf, "%-*s", (int)kw, "key");
    os << buf;
    for (const auto& l : labels) {
        std::snprintf(buf, sizeof buf, "  %18.18s", l.c_str());
        os << buf;
    }
    if (ratios && results.size() >= 2) os << "       ratio";
    os << "\n";
    for (const auto& k : order) {
        bool everywhere = true;
        for (const auto& v : values) everywhere = everywhere && v.count(k);
        if (results.size() > 1 && !everywhere) continue;
        std::snprintf(buf, sizeof buf, "%-*.*s", (int)kw, (int)kw, k.c_str());
        os << buf;
        for (const auto& v : values) {
            std::snprintf(buf, sizeof buf, "  %18.6g", v.at(k));
            os << buf;
        }
        if (ratios && results.size() >= 2) {
            const double a = values[0].at(k), b = values[1].at(k);
            if (a != 0) std::snprintf(buf, sizeof buf, "  %10.3f", b / a);
            else std::snprintf(buf, sizeof buf, "  %10s", "-");
            os << buf;
        }
        os << "\n";
    }
    return os.str();
}

}  // namespace vgr::bench
