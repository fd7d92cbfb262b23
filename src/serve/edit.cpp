// Owns: the implementation of edit.hpp — label selection, the row operations behind remove / keep /
// duplicate, the trajectory arithmetic of move and scale, and the dry run of an edit list's labels.
#include "serve/edit.hpp"

#include <cmath>

#include "host/errors.hpp"

namespace vgr::serve {

namespace {

// Why a label cannot be used on a model with `labels` channels, or "" when it can.
std::string unknown_label(const ModelConfig& c, int label) {
    if (c.labels <= 0) return "label " + std::to_string(label) + " is unknown: the model has no label channels";
    if (label < 1 || label > c.labels)
        return "label " + std::to_string(label) + " is unknown: the model's labels are 1.." + std::to_string(c.labels);
    return {};
}

std::string no_gaussian(int label) { return "no Gaussian carries label " + std::to_string(label); }

// Keeps the rows i with keep[i] != 0 of every parameter array, in order.
void keep_rows(HostModel& m, const std::vector<char>& keep) {
    size_t n = 0;
    for (const auto& g : param_groups(m.config)) {
        auto& v = group_vector(m, g.group);
        const size_t w = (size_t)g.width;
        n = 0;
        for (size_t i = 0; i < m.count; ++i) {
            if (!keep[i]) continue;
            if (n != i) std::copy(v.begin() + i * w, v.begin() + (i + 1) * w, v.begin() + n * w);
            ++n;
        }
        v.resize(n * w);
    }
    m.count = n;
}

// Appends a copy of rows `ids` of every parameter array.
void append_rows(HostModel& m, const std::vector<size_t>& ids) {
    for (const auto& g : param_groups(m.config)) {
        auto& v = group_vector(m, g.group);
        const size_t w = (size_t)g.width;
        v.reserve(v.size() + ids.size() * w);
        for (size_t i : ids) {
            const size_t at = i * w;
            for (size_t k = 0; k < w; ++k) v.push_back(v[at + k]);
        }
    }
    m.count += ids.size();
}

void shift_means(HostModel& m, const std::vector<size_t>& ids, const std::array<double, 3>& d) {
    for (size_t i : ids)
        for (int k = 0; k < 3; ++k) m.means[3 * i + k] = (float)((double)m.means[3 * i + k] + d[k]);
}

std::vector<char> row_flags(size_t n, const std::vector<size_t>& ids, char value) {
    std::vector<char> f(n, (char)!value);
    for (size_t i : ids) f[i] = value;
    return f;
}

}  // namespace

const char* edit_name(EditKind k) {
    switch (k) {
        case EditKind::Remove: return "remove";
        case EditKind::Keep: return "keep";
        case EditKind::Move: return "move";
        case EditKind::Scale: return "scale";
        case EditKind::Duplicate: return "duplicate";
        case EditKind::Appearance: return "appearance";
    }
    return "?";
}

nlohmann::json Edit::to_json() const {
    nlohmann::json j = {{"op", edit_name(kind)}};
    if (is_geometry()) j["label"] = label;
    if (kind == EditKind::Move || kind == EditKind::Duplicate) j["offset"] = {offset[0], offset[1], offset[2]};
    if (kind == EditKind::Scale) j["factor"] = factor;
    if (kind == EditKind::Appearance) {
        j["frame"] = frame;
        j["image"] = image;
        if (!mask.empty()) j["mask"] = mask;
        j["steps"] = steps;
    }
    return j;
}

void check_label(const ModelConfig& c, int label) {
    const std::string why = unknown_label(c, label);
    if (!why.empty()) throw InputError(why);
}

bool carries_label(const HostModel& m, size_t i, int label) {
    return m.attributes[i * (size_t)m.config.attributes() + (size_t)(label - 1)] > kLabelThreshold;
}

std::vector<size_t> select_label(const HostModel& m, int label) {
    check_label(m.config, label);
    std::vector<size_t> ids;
    for (size_t i = 0; i < m.count; ++i)
        if (carries_label(m, i, label)) ids.push_back(i);
    if (ids.empty()) throw InputError(no_gaussian(label));
    return ids;
}

size_t remove_label(HostModel& m, int label) {
    const auto ids = select_label(m, label);
    keep_rows(m, row_flags(m.count, ids, 0));
    return ids.size();
}

size_t keep_label(HostModel& m, int label) {
    const auto ids = select_label(m, label);
    keep_rows(m, row_flags(m.count, ids, 1));
    return ids.size();
}

size_t move_label(HostModel& m, int label, const std::array<double, 3>& d) {
    const auto ids = select_label(m, label);
    shift_means(m, ids, d);
    return ids.size();
}

CentroidTrajectory centroid_trajectory(const HostModel& m, const std::vector<size_t>& ids) {
    const size_t row = (size_t)m.config.nb() * 3;
    CentroidTrajectory c;
    c.coefs.assign(row, 0.0);
    for (size_t i : ids) {
        for (int k = 0; k < 3; ++k) c.mean[k] += m.means[3 * i + k];
        for (size_t e = 0; e < row; ++e) c.coefs[e] += m.pos_coefs[i * row + e];
    }
    const double n = ids.empty() ? 1.0 : (double)ids.size();
    for (auto& v : c.mean) v /= n;
    for (auto& v : c.coefs) v /= n;
    return c;
}

size_t scale_label(HostModel& m, int label, double s) {
    if (!(s > 0) || !std::isfinite(s)) throw InputError("scale factor " + std::to_string(s) + " must be a finite number > 0");
    const auto ids = select_label(m, label);
    const CentroidTrajectory c = centroid_trajectory(m, ids);
    const size_t row = c.coefs.size();
    const double log_s = std::log(s);
    for (size_t i : ids) {
        for (int k = 0; k < 3; ++k) {
            float& mean = m.means[3 * i + k];
            mean = (float)(s * mean + (1 - s) * c.mean[k]);
            float& ls = m.log_scales[3 * i + k];
            ls = (float)(ls + log_s);
        }
        for (size_t e = 0; e < row; ++e) {
            float& p = m.pos_coefs[i * row + e];
            p = (float)(s * p + (1 - s) * c.coefs[e]);
        }
    }
    return ids.size();
}

size_t duplicate_label(HostModel& m, int label, const std::array<double, 3>& d) {
    const auto ids = select_label(m, label);
    const size_t first = m.count;
    append_rows(m, ids);
    std::vector<size_t> copies(ids.size());
    for (size_t k = 0; k < ids.size(); ++k) copies[k] = first + k;
    shift_means(m, copies, d);
    return ids.size();
}

size_t apply_geometry_edit(HostModel& m, const Edit& e) {
    switch (e.kind) {
        case EditKind::Remove: return remove_label(m, e.label);
        case EditKind::Keep: return keep_label(m, e.label);
        case EditKind::Move: return move_label(m, e.label, e.offset);
        case EditKind::Scale: return scale_label(m, e.label, e.factor);
        case EditKind::Duplicate: return duplicate_label(m, e.label, e.offset);
        case EditKind::Appearance: break;
    }
    throw InputError("apply_geometry_edit: an appearance edit is not a geometry edit");
}

void check_edit_labels(const HostModel& m, const std::vector<Edit>& edits) {
    // Label membership [N,K] only, edited the way the row operations edit the model.
    const size_t K = (size_t)std::max(m.config.labels, 0);
    std::vector<char> member(m.count * K);
    for (size_t i = 0; i < m.count; ++i)
        for (size_t k = 0; k < K; ++k) member[i * K + k] = carries_label(m, i, (int)k + 1);
    size_t n = m.count;
    bool changed = false;  // an earlier edit changed which Gaussians carry which label
    for (const Edit& e : edits) {
        if (!e.is_geometry()) continue;
        const std::string what = std::string("--") + edit_name(e.kind) + " " + std::to_string(e.label) + ": ";
        const std::string why = unknown_label(m.config, e.label);
        if (!why.empty()) throw InputError(what + why);
        const size_t k = (size_t)(e.label - 1);
        size_t selected = 0;
        for (size_t i = 0; i < n; ++i) selected += member[i * K + k] ? 1 : 0;
        if (selected == 0) throw InputError(what + no_gaussian(e.label) + (changed ? " after the edits before it" : ""));
        if (e.kind != EditKind::Remove && e.kind != EditKind::Keep && e.kind != EditKind::Duplicate) continue;
        std::vector<char> next;
        for (size_t i = 0; i < n; ++i) {
            const bool has = member[i * K + k] != 0;
            if ((e.kind == EditKind::Remove && has) || (e.kind == EditKind::Keep && !has)) continue;
            next.insert(next.end(), member.begin() + i * K, member.begin() + (i + 1) * K);
        }
        if (e.kind == EditKind::Duplicate)
            for (size_t i = 0; i < n; ++i)
                if (member[i * K + k]) next.insert(next.end(), member.begin() + i * K, member.begin() + (i + 1) * K);
        member.swap(next);
        n = member.size() / K;
        changed = true;
    }
}

}  // namespace vgr::serve
