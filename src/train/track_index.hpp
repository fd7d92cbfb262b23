// Owns: TrackIndex, every track of a scene's motion prior (all query frames, in s.tracks' order times the
// points) with, per frame, its visible ones binned on a grid for neighbour searches. Used by the
// initialisation (init.cpp: co-moving neighbours carry short tracks) and the occlusion depth
// (occlusion_depth.cpp).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <utility>
#include <vector>

#include "train/scene.hpp"

namespace vgr {

// Every track of the scene's prior (all query frames) and, per frame, its visible ones binned on a grid of
// `cell` px: where a seed track is not visible, the tracks near it that moved with it carry it on.
class TrackIndex {
public:
    TrackIndex(const Scene& s, float cell) : T_(s.frames), N_(s.track_points), cell_(cell) {
        cw_ = (int)std::ceil((s.width + 1.0f) / cell) + 1;
        ch_ = (int)std::ceil((s.height + 1.0f) / cell) + 1;
        for (const auto& [q, tr] : s.tracks)
            for (int p = 0; p < N_; ++p) base_.push_back(tr.data() + (size_t)p * 4);
        start_.resize(T_);
        ids_.resize(T_);
        std::vector<std::pair<int, uint32_t>> binned;
        for (int t = 0; t < T_; ++t) {
            binned.clear();
            for (size_t k = 0; k < base_.size(); ++k) {
                const float* d = at(k, t);
                if (d[2] > 0.5f) binned.emplace_back(cell_of(d[0], d[1]), (uint32_t)k);
            }
            std::sort(binned.begin(), binned.end());
            auto& st = start_[t];
            st.assign((size_t)cw_ * ch_ + 1, 0);
            for (const auto& b : binned) ++st[(size_t)b.first + 1];
            for (size_t c = 1; c < st.size(); ++c) st[c] += st[c - 1];
            ids_[t].resize(binned.size());
            for (size_t j = 0; j < binned.size(); ++j) ids_[t][j] = binned[j].second;
        }
    }
    size_t size() const { return base_.size(); }
    // x, y, visible, confidence of track k at frame t.
    const float* at(size_t k, int t) const { return base_[k] + (size_t)t * N_ * 4; }
    bool seen(size_t k, int t) const { return t >= 0 && t < T_ && at(k, t)[2] > 0.5f; }
    // Calls f(k) for every track visible at frame t in the 3x3 cells around (x, y).
    template <class F> void near(int t, float x, float y, F&& f) const {
        const auto [cx, cy] = cell_xy(x, y);
        for (int yy = std::max(cy - 1, 0); yy <= std::min(cy + 1, ch_ - 1); ++yy) {
            const size_t c0 = (size_t)yy * cw_ + std::max(cx - 1, 0), c1 = (size_t)yy * cw_ + std::min(cx + 1, cw_ - 1);
            for (uint32_t j = start_[t][c0]; j < start_[t][c1 + 1]; ++j) f((size_t)ids_[t][j]);
        }
    }
    // The same cell by cell: f(cell, k), the tracks of one cell in a row.
    template <class F> void near_by_cell(int t, float x, float y, F&& f) const {
        const auto [cx, cy] = cell_xy(x, y);
        for (int yy = std::max(cy - 1, 0); yy <= std::min(cy + 1, ch_ - 1); ++yy)
            for (int xx = std::max(cx - 1, 0); xx <= std::min(cx + 1, cw_ - 1); ++xx) {
                const size_t c = (size_t)yy * cw_ + xx;
                for (uint32_t j = start_[t][c]; j < start_[t][c + 1]; ++j) f(c, (size_t)ids_[t][j]);
            }
    }

private:
    // The cell of a position, clamped to the grid (positions off the image fall in its border cells; clamped
    // as floats first, so that a position far off a fine grid cannot overflow the int).
    std::pair<int, int> cell_xy(float x, float y) const {
        const auto cell = [this](float v, int n) {
            return (int)std::clamp(std::floor((v + 0.5f) / cell_), 0.f, (float)(n - 1));
        };
        return {cell(x, cw_), cell(y, ch_)};
    }
    int cell_of(float x, float y) const {
        const auto [cx, cy] = cell_xy(x, y);
        return cy * cw_ + cx;
    }
    int T_, N_;
    float cell_;
    int cw_ = 0, ch_ = 0;
    std::vector<const float*> base_;             // per track: its point's row at frame 0
    std::vector<std::vector<uint32_t>> start_;  // [T][cells + 1] offsets into ids_[t]
    std::vector<std::vector<uint32_t>> ids_;    // [T][visible tracks] sorted by cell
};

}  // namespace vgr
