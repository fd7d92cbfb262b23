// Owns: the checked JSON field reads of json_fields.hpp.
#include "io/json_fields.hpp"

#include <cmath>

#include "host/errors.hpp"
#include "io/atomic_file.hpp"

namespace vgr::io {
namespace {

// The value as written, shortened for a one-line message.
std::string shown(const nlohmann::json& v) {
    std::string s = v.dump();
    if (s.size() > 40) s = s.substr(0, 37) + "...";
    return s;
}

}  // namespace

nlohmann::json read_json_file(const std::string& path) {
    const std::string text = read_file(path);
    try {
        return nlohmann::json::parse(text);
    } catch (const std::exception&) {
        throw InputError(path + ": not valid JSON");
    }
}

std::string json_excerpt(const nlohmann::json& v) { return shown(v); }

long long json_int_value(const nlohmann::json& v, long long lo, long long hi, const std::string& what,
                         const std::string& source) {
    bool ok = false;
    long long x = 0;
    if (v.is_number_unsigned()) {
        const auto u = v.get<unsigned long long>();
        ok = u <= (unsigned long long)hi && (long long)u >= lo;
        x = (long long)u;
    } else if (v.is_number_integer()) {
        x = v.get<long long>();
        ok = x >= lo && x <= hi;
    } else if (v.is_number_float()) {
        const double d = v.get<double>();
        ok = std::isfinite(d) && std::fabs(d) < 9e18 && d == std::floor(d) && d >= (double)lo && d <= (double)hi;
        if (ok) x = (long long)d;
    }
    if (!ok)
        throw InputError(source + ": " + what + " must be an integer in " + std::to_string(lo) + ".." + std::to_string(hi) +
                         " (is " + shown(v) + ")");
    return x;
}

long long json_int(const nlohmann::json& j, const std::string& key, long long lo, long long hi, const std::string& source) {
    if (!j.is_object() || !j.contains(key)) throw InputError(source + ": no '" + key + "'");
    return json_int_value(j[key], lo, hi, "'" + key + "'", source);
}

long long json_int(const nlohmann::json& j, const std::string& key, long long lo, long long hi, long long fallback,
                   const std::string& source) {
    if (!j.is_object() || !j.contains(key)) return fallback;
    return json_int_value(j[key], lo, hi, "'" + key + "'", source);
}

double json_number(const nlohmann::json& j, const std::string& key, double fallback, const std::string& source) {
    if (!j.is_object() || !j.contains(key)) return fallback;
    const auto& v = j[key];
    if (!v.is_number() || !std::isfinite(v.get<double>()))
        throw InputError(source + ": '" + key + "' must be a finite number (is " + shown(v) + ")");
    return v.get<double>();
}

std::string json_string(const nlohmann::json& j, const std::string& key, const std::string& fallback,
                        const std::string& source) {
    if (!j.is_object() || !j.contains(key)) return fallback;
    const auto& v = j[key];
    if (!v.is_string()) throw InputError(source + ": '" + key + "' must be a string (is " + shown(v) + ")");
    return v.get<std::string>();
}

}  // namespace vgr::io
