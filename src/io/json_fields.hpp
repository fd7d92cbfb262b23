// Owns: reading the typed fields of vgr's JSON manifests (scene.json, model.json, ...) with one-line
// InputErrors that name the file, the field, what it holds and what is allowed — never nlohmann's own
// exception text.
#pragma once

#include <string>

#include <nlohmann/json.hpp>

namespace vgr::io {

// The file parsed as JSON; InputError "FILE: not valid JSON" (or "cannot open FILE").
nlohmann::json read_json_file(const std::string& path);

// The text of a value in a message: at most 40 characters of its JSON.
std::string json_excerpt(const nlohmann::json& v);

// j[key] as an integer in [lo, hi] (a JSON integer, not 2.5 or "2"). `file` names the manifest in the
// message, e.g. "scene.json: 'width' must be an integer in 8..16384, it is \"32\"". The _or forms give
// `fallback` when the key is absent (a present key must still be valid).
long long json_int(const nlohmann::json& j, const std::string& key, const std::string& file, long long lo, long long hi);
long long json_int_or(const nlohmann::json& j, const std::string& key, long long fallback, const std::string& file,
                      long long lo, long long hi);
// j[key] as a finite number in [lo, hi].
double json_number(const nlohmann::json& j, const std::string& key, const std::string& file, double lo, double hi);
double json_number_or(const nlohmann::json& j, const std::string& key, double fallback, const std::string& file, double lo,
                      double hi);

}  // namespace vgr::io
