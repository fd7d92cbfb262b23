// Owns: checked reads of the fields of vgr's JSON manifests (model.json, scene.json, state.json): a value
// of the wrong type, a missing field or a number outside its range is an InputError naming the file and
// the field, never a nlohmann exception or an out-of-range conversion (a float too large for an int is
// undefined behaviour in the cast nlohmann's get<int>() makes).
#pragma once

#include <string>

#include <nlohmann/json.hpp>

namespace vgr::io {

// The integer j[key] in [lo, hi] (a float is taken when it holds an integer). InputError
// "SOURCE: 'KEY' must be an integer in LO..HI (is VALUE)" or "SOURCE: no 'KEY'" otherwise.
long long json_int(const nlohmann::json& j, const std::string& key, long long lo, long long hi, const std::string& source);
// The same with `fallback` when j has no `key`.
long long json_int(const nlohmann::json& j, const std::string& key, long long lo, long long hi, long long fallback,
                   const std::string& source);
// The finite number j[key] (`fallback` when absent).
double json_number(const nlohmann::json& j, const std::string& key, double fallback, const std::string& source);
// The string j[key] (`fallback` when absent).
std::string json_string(const nlohmann::json& j, const std::string& key, const std::string& fallback,
                        const std::string& source);
// The same checks for a value on its own; `what` names it in the message ("'order' entry 3").
long long json_int_value(const nlohmann::json& v, long long lo, long long hi, const std::string& what,
                         const std::string& source);

// The file parsed as JSON; InputError "FILE: not valid JSON" (or "cannot open FILE").
nlohmann::json read_json_file(const std::string& path);
// A value as written, shortened for a one-line message (at most 40 characters).
std::string json_excerpt(const nlohmann::json& v);

}  // namespace vgr::io
