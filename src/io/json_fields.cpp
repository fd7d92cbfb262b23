// Owns: the field readers of json_fields.hpp.
#include "io/json_fields.hpp"

#include <cmath>
#include <cstdio>

#include "host/errors.hpp"
#include "io/atomic_file.hpp"

namespace vgr::io {

nlohmann::json read_json_file(const std::string& path) {
    const std::string text = read_file(path);
    try {
        return nlohmann::json::parse(text);
    } catch (const std::exception&) {
        throw InputError(path + ": not valid JSON");
    }
}

std::string json_excerpt(const nlohmann::json& v) {
    std::string s = v.dump();
    if (s.size() > 40) s = s.substr(0, 37) + "...";
    return s;
}

namespace {

std::string range_text(long long lo, long long hi) { return std::to_string(lo) + ".." + std::to_string(hi); }

std::string number_text(double v) {
    char b[32];
    std::snprintf(b, sizeof b, "%g", v);
    return b;
}

}  // namespace

long long json_int(const nlohmann::json& j, const std::string& key, const std::string& file, long long lo, long long hi) {
    const std::string what = file + ": '" + key + "' must be an integer in " + range_text(lo, hi);
    if (!j.is_object() || !j.contains(key)) throw InputError(what + ", it is missing");
    const auto& v = j[key];
    bool ok = v.is_number_integer();
    long long x = 0;
    if (ok && v.is_number_unsigned()) {
        const auto u = v.get<unsigned long long>();
        ok = u <= (unsigned long long)hi;
        x = (long long)u;
    } else if (ok) {
        x = v.get<long long>();
    }
    if (!ok || x < lo || x > hi) throw InputError(what + ", it is " + json_excerpt(v));
    return x;
}

long long json_int_or(const nlohmann::json& j, const std::string& key, long long fallback, const std::string& file,
                      long long lo, long long hi) {
    if (!j.is_object() || !j.contains(key)) return fallback;
    return json_int(j, key, file, lo, hi);
}

double json_number(const nlohmann::json& j, const std::string& key, const std::string& file, double lo, double hi) {
    const std::string what = file + ": '" + key + "' must be a number in [" + number_text(lo) + ", " + number_text(hi) + "]";
    if (!j.is_object() || !j.contains(key)) throw InputError(what + ", it is missing");
    const auto& v = j[key];
    const double x = v.is_number() ? v.get<double>() : NAN;
    if (!std::isfinite(x) || x < lo || x > hi) throw InputError(what + ", it is " + json_excerpt(v));
    return x;
}

double json_number_or(const nlohmann::json& j, const std::string& key, double fallback, const std::string& file, double lo,
                      double hi) {
    if (!j.is_object() || !j.contains(key)) return fallback;
    return json_number(j, key, file, lo, hi);
}

}  // namespace vgr::io
