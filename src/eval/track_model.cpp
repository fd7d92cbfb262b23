// Owns: the implementation of track_model.hpp — the weights pass at each query frame, the surface and depth
// gate on the host, the blend of the kept Gaussians' trajectories on the device, the per-frame renders for
// occlusion, and the decision rule.
#include "eval/track_model.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <memory>

#include "../../kernels/track/track_constants.h"

#include "host/errors.hpp"
#include "io/atomic_file.hpp"
#include "vgr/splat.hpp"

namespace vgr::eval {

const char* occlusion_rule_name(OcclusionRule r) {
    switch (r) {
        case OcclusionRule::Alpha: return "alpha";
        case OcclusionRule::Background: return "background";
        case OcclusionRule::Median: return "median";
    }
    return "?";
}

const char* blend_name(Blend b) {
    switch (b) {
        case Blend::Mean: return "mean";
        case Blend::Median: return "median";
        case Blend::Trimmed: return "trimmed";
    }
    return "?";
}

const std::vector<float>& TrackReadout::depth_by(OcclusionRule rule) const {
    switch (rule) {
        case OcclusionRule::Background: return d_background;
        case OcclusionRule::Median: return d_median;
        default: return d_alpha;
    }
}

namespace {

// Gaussian i's depth at the frame whose trajectory basis is `basis` ([NB]).
float gaussian_depth(const HostModel& m, uint32_t i, const std::vector<double>& basis) {
    const int NB = m.config.nb();
    double z = m.means[3 * (size_t)i + 2];
    for (int j = 0; j < NB; ++j) z += basis[(size_t)j] * m.pos_coefs[((size_t)i * NB + j) * 3 + 2];
    return (float)z;
}

// 98th minus 2nd percentile of the Gaussians' depths over the clip (a sample of Gaussians and frames).
float depth_span(const HostModel& m) {
    const auto z = sampled_depths(m);
    if (z.empty()) return 0.f;
    return (float)(z[(size_t)(0.98 * (z.size() - 1))] - z[(size_t)(0.02 * (z.size() - 1))]);
}

// Which of a query pixel's Gaussians (ids hid, weights hw, [K] in compositing order, 0xffffffff ends them)
// show the surface the model labels there (TrackOptions::label_surface): the pixel's blended label
// channels name an object (the largest channel, if above half the pixel's weight) or the background; kept
// are the Gaussians whose own largest label is that object's and above 0.5, or, on the background, those
// with no label above 0.5. Where the kept ones hold less than a fifth of the weight, or the model has no
// labels, all are kept. Returns the kept weight; *surface <- the surface's class (surface_classes()), or
// kAnySurface where all are kept.
constexpr int kAnySurface = -2;
float label_surface(const HostModel& m, const std::vector<int>& cls, const uint32_t* hid, const float* hw, int K,
                    float total, std::vector<uint8_t>& keep, int* surface) {
    keep.assign((size_t)K, 1);
    *surface = kAnySurface;
    const int NL = m.config.labels, A = m.config.attributes();
    if (NL <= 0) return total;
    std::vector<float> blended((size_t)NL, 0.f);
    for (int e = 0; e < K && hid[e] != 0xffffffffu; ++e)
        for (int j = 0; j < NL; ++j) blended[(size_t)j] += hw[e] * m.attributes[(size_t)hid[e] * A + j];
    const int obj = (int)(std::max_element(blended.begin(), blended.end()) - blended.begin());
    const int want = blended[(size_t)obj] > 0.5f * total ? obj : -1;
    float kept = 0.f;
    for (int e = 0; e < K && hid[e] != 0xffffffffu; ++e) {
        keep[(size_t)e] = cls[hid[e]] == want;
        if (keep[(size_t)e]) kept += hw[e];
    }
    if (kept >= 0.2f * total) {
        *surface = want;
        return kept;
    }
    keep.assign((size_t)K, 1);
    return total;
}

// Every Gaussian's labelled surface: its largest label channel where that is above 0.5, else -1 (the
// background); empty without label channels.
std::vector<int> surface_classes(const HostModel& m) {
    const int NL = m.config.labels, A = m.config.attributes();
    std::vector<int> cls;
    if (NL <= 0) return cls;
    cls.resize(m.count);
    for (size_t i = 0; i < m.count; ++i) {
        const float* a = &m.attributes[i * A];
        int best = 0;
        for (int j = 1; j < NL; ++j)
            if (a[j] > a[best]) best = j;
        cls[i] = a[best] > 0.5f ? best : -1;
    }
    return cls;
}

}  // namespace

void apply_occlusion(TrackReadout& r, OcclusionRule rule, float margin, float min_share, float min_surface_share) {
    TrackSet& s = r.tracks;
    const int T = s.frames;
    const float eps = margin * std::max(r.depth_span, 1e-6f);
    const auto& d = r.depth_by(rule);
    for (size_t n = 0; n < s.size(); ++n)
        for (int t = 0; t < T; ++t) {
            const size_t k = n * T + t;
            const float x = s.xy[2 * k], y = s.xy[2 * k + 1];
            const bool outside = !(x >= -0.5f && y >= -0.5f && x < s.width - 0.5f && y < s.height - 0.5f);
            const bool behind = r.z[k] > d[k] + eps;
            const bool other = min_share > 0 && !r.share.empty() && r.share[k] < min_share;
            const bool off_surface =
                min_surface_share > 0 && !r.surface_share.empty() && r.surface_share[k] < min_surface_share;
            s.occluded[k] = (outside || behind || other || off_surface) && t != (int)s.queries[3 * n] ? 1 : 0;
        }
}

void write_readout_details_csv(const std::string& path, const TrackReadout& r, OcclusionRule rule) {
    const TrackSet& s = r.tracks;
    const size_t T = (size_t)s.frames, N = s.size();
    const auto& d = r.depth_by(rule);
    if (r.z.size() != N * T || d.size() != N * T || r.share.size() != N * T || r.surface_share.size() != N * T)
        throw InputError("cannot write " + path + ": the read-out holds no depths for its tracks");
    const float span = std::max(r.depth_span, 1e-6f);
    std::string text = "query,t,z,depth,behind,share,surface_share\n";
    char row[192];
    for (size_t n = 0; n < N; ++n)
        for (size_t t = 0; t < T; ++t) {
            const size_t k = n * T + t;
            std::snprintf(row, sizeof row, "%zu,%zu,%.6g,%.6g,%.6g,%.6g,%.6g\n", n, t, r.z[k], d[k],
                          (r.z[k] - d[k]) / span, r.share[k], r.surface_share[k]);
            text += row;
        }
    io::write_file_atomic(path, text);
}

TrackReadout track_model(Runtime& rt, const HostModel& m, const TrackSet& q, const TrackOptions& o,
                         std::vector<std::vector<float>>* frames_out) {
    const ModelConfig& c = m.config;
    const int T = c.frames, W = c.width, H = c.height, NB = c.nb();
    if (m.count == 0) throw InputError("the model holds no Gaussian to track");
    check_queries(q, T, W, H, "queries");
    const int K = std::max(1, o.max_gaussians);
    if (o.blend != Blend::Mean && K > VGR_TRACK_MAX_K)
        throw InputError("the " + std::string(blend_name(o.blend)) + " blend reads at most " + std::to_string(VGR_TRACK_MAX_K) +
                         " Gaussians per query pixel (asked for " + std::to_string(K) + ")");
    if (o.blend == Blend::Trimmed && !(o.trim > 0 && o.trim <= 1))
        throw InputError("--trim must be in (0, 1] (a fraction of the image's shorter side)");
    const size_t N = q.size();
    TrackReadout r;
    r.tracks = q;
    r.tracks.width = W;
    r.tracks.height = H;
    r.tracks.resize(N, T);
    r.tracks.queries = q.queries;
    r.z.assign(N * T, 0.f);
    r.d_alpha.assign(N * T, 0.f);
    r.d_background.assign(N * T, 0.f);
    r.d_median.assign(N * T, 0.f);
    r.support.assign(N, 0.f);
    r.share.assign(N * T, 1.f);
    r.surface_share.assign(N * T, 1.f);
    r.depth_span = depth_span(m);

    const GaussianBuffers g = upload_model(rt, m, m.count);
    const std::string traj = "-DTRAJ_P=" + std::to_string(c.P) + " -DTRAJ_L=" + std::to_string(c.L);
    const bool robust = o.blend != Blend::Mean;
    Kernel k_blend = rt.kernel("track/track.cl", robust ? "track_blend_robust" : "track_blend", traj);
    Kernel k_sample = rt.kernel("track/track.cl", "track_sample");
    const size_t wg = std::min<size_t>(64, rt.device().max_work_group_size);
    SplatCamera cam;
    cam.bg = {c.background[0], c.background[1], c.background[2]};
    cam.bg_depth = c.background_depth;
    SplatConfig sc;
    sc.width = W;
    sc.height = H;
    use_basis(sc, c);
    sc.C = 0;
    SplatEngine engine(rt, sc);
    auto none = rt.alloc<float>(1, "track.no_extras");
    const GaussianBuffers view = g.view(none, g.count);

    // 1. The weights pass at each query frame, then the depth gate on the host.
    const std::vector<int> cls = surface_classes(m);
    std::vector<int> surface(N, kAnySurface);  // the labelled surface each query shows
    std::vector<uint32_t> ids(N * K, 0xffffffffu);
    std::vector<float> wts(N * K, 0.f);
    {
        std::map<int, std::vector<size_t>> by_frame;
        for (size_t n = 0; n < N; ++n) by_frame[(int)q.queries[3 * n]].push_back(n);
        for (const auto& [tq, rows] : by_frame) {
            std::vector<float> pts;
            for (size_t n : rows) pts.insert(pts.end(), {q.queries[3 * n + 1], q.queries[3 * n + 2]});
            auto dpts = rt.upload(pts, "track.queries");
            auto dids = rt.alloc<uint32_t>(rows.size() * K, "track.ids");
            auto dw = rt.alloc<float>(rows.size() * K, "track.weights");
            auto dcount = rt.alloc<uint32_t>(rows.size(), "track.counts");
            engine.forward(view, cam, (float)c.tau(tq));
            engine.point_weights(dpts, rows.size(), K, dids, dw, dcount);
            const auto hid = rt.read(dids);
            const auto hw = rt.read(dw);
            const auto basis = trajectory_basis(c.P, c.L, c.tau(tq));
            auto z_of = [&](uint32_t i) { return gaussian_depth(m, i, basis); };
            for (size_t k = 0; k < rows.size(); ++k) {
                const size_t n = rows[k];
                float total = 0.f;
                for (int e = 0; e < K; ++e) total += hw[k * K + e];
                r.support[n] = total;
                std::vector<uint8_t> keep((size_t)K, 1);
                const float shown = o.label_surface
                                        ? label_surface(m, cls, &hid[k * K], &hw[k * K], K, total, keep, &surface[n])
                                        : total;
                float zstar = 0.f, cum = 0.f;
                for (int e = 0; e < K && hid[k * K + e] != 0xffffffffu; ++e) {
                    if (!keep[(size_t)e]) continue;
                    cum += hw[k * K + e];
                    if (cum >= 0.5f * shown) {
                        zstar = z_of(hid[k * K + e]);
                        break;
                    }
                }
                const float gate = o.gate >= 0 ? o.gate * std::max(r.depth_span, 1e-6f) : -1.f;
                for (int e = 0; e < K && hid[k * K + e] != 0xffffffffu; ++e) {
                    const uint32_t i = hid[k * K + e];
                    if (!keep[(size_t)e] || (gate >= 0 && std::abs(z_of(i) - zstar) > gate)) continue;
                    ids[n * K + e] = i;
                    wts[n * K + e] = hw[k * K + e];
                }
            }
        }
    }

    // 2. The gated mean trajectory of every query at every frame, on the device.
    if (N > 0) {
        std::vector<float> basis((size_t)T * std::max(NB, 1), 0.f);
        for (int t = 0; t < T; ++t) {
            const auto b = trajectory_basis(c.P, c.L, c.tau(t));
            for (int j = 0; j < NB; ++j) basis[(size_t)t * NB + j] = (float)b[j];
        }
        auto dbasis = rt.upload(basis, "track.basis");
        auto dids = rt.upload(ids, "track.ids");
        auto dw = rt.upload(wts, "track.gated_weights");
        auto dout = rt.alloc<float>(N * T * 4, "track.blended");
        // The motion from each query's frame (or, without `displacement`, the positions), robustly blended.
        std::vector<int32_t> qframes(robust ? N : 1, -1);
        for (size_t n = 0; robust && o.displacement && n < N; ++n) qframes[n] = (int32_t)q.queries[3 * n];
        auto dq = rt.upload(qframes, "track.query_frames");  // alive until the launch below has run
        if (robust) {
            const float trim_px = o.blend == Blend::Trimmed ? o.trim * (float)std::min(W, H) : 0.f;
            k_blend.args((uint32_t)N, K, T, W, H, trim_px, dids, dw, dq, g.means, g.pos_coefs, dbasis, dout);
        } else {
            k_blend.args((uint32_t)N, K, T, W, H, dids, dw, g.means, g.pos_coefs, dbasis, dout);
        }
        rt.launch(k_blend, Range(round_up(N, wg), (size_t)T), Range(wg, 1));
        const auto out = rt.read(dout);
        for (size_t n = 0; n < N; ++n) {
            const int tq = (int)q.queries[3 * n];
            const float qx = q.queries[3 * n + 1], qy = q.queries[3 * n + 2];
            const float* at_q = &out[(n * T + tq) * 4];
            const bool drawn = at_q[3] > 1e-6f;
            // With `displacement`, the query plus the blended motion from the query frame (the robust blends give
            // that motion itself, zero at the query frame); nothing drawn at the query: the point stays where it
            // was queried.
            const float ox = drawn && o.displacement ? (robust ? qx : qx - at_q[0]) : 0.f;
            const float oy = drawn && o.displacement ? (robust ? qy : qy - at_q[1]) : 0.f;
            for (int t = 0; t < T; ++t) {
                const size_t e = n * T + t;
                const float* v = &out[e * 4];
                r.tracks.xy[2 * e] = drawn ? v[0] + ox : qx;
                r.tracks.xy[2 * e + 1] = drawn ? v[1] + oy : qy;
                r.z[e] = drawn ? v[2] : c.background_depth;
            }
            r.tracks.xy[2 * (n * T + tq)] = qx;
            r.tracks.xy[2 * (n * T + tq) + 1] = qy;
        }
    }

    // Each query's own Gaussians, sorted, for the share test.
    std::vector<std::vector<uint32_t>> own(N);
    for (size_t n = 0; n < N; ++n) {
        for (int e = 0; e < K; ++e)
            if (wts[n * K + e] > 0) own[n].push_back(ids[n * K + e]);
        std::sort(own[n].begin(), own[n].end());
    }

    // 3. Depth at every frame, sampled at every tracked position, and the share of the weight drawn there that
    // belongs to the query's own Gaussians (the weights pass at the tracked positions).
    {
        auto pts = rt.alloc<float>(std::max<size_t>(N, 1) * 2, "track.points");
        auto s_depth = rt.alloc<float>(std::max<size_t>(N, 1) * 2, "track.depth_samples");
        auto tids = rt.alloc<uint32_t>(std::max<size_t>(N, 1) * K, "track.ids_at_t");
        auto tw = rt.alloc<float>(std::max<size_t>(N, 1) * K, "track.weights_at_t");
        auto tcount = rt.alloc<uint32_t>(std::max<size_t>(N, 1), "track.counts_at_t");
        for (int t = 0; t < T; ++t) {
            engine.forward(view, cam, (float)c.tau(t));
            if (frames_out) frames_out->push_back(rt.read(engine.color()));
            if (N == 0) continue;
            std::vector<float> p(2 * N);
            for (size_t n = 0; n < N; ++n) {
                p[2 * n] = r.tracks.xy[2 * (n * T + t)];
                p[2 * n + 1] = r.tracks.xy[2 * (n * T + t) + 1];
            }
            rt.write(pts, p);
            // [depth (background filled), alpha] at each point.
            k_sample.args((uint32_t)N, 1, W, H, pts, engine.depth(), engine.alpha(), s_depth);
            rt.launch(k_sample, Range(round_up(N, wg)), Range(wg));
            const auto s = rt.read(s_depth);
            for (size_t n = 0; n < N; ++n) {
                const float db = s[2 * n], a = s[2 * n + 1];
                r.d_background[n * T + t] = db;
                r.d_alpha[n * T + t] = a > 1e-6f ? (db - (1.f - a) * c.background_depth) / a : c.background_depth;
            }
            engine.point_weights(pts, N, K, tids, tw, tcount);
            const auto hid = rt.read(tids);
            const auto hw = rt.read(tw);
            const auto basis_t = trajectory_basis(c.P, c.L, c.tau(t));
            for (size_t n = 0; n < N; ++n) {
                double mine = 0, same = 0, all = 0;
                for (int e = 0; e < K && hid[n * K + e] != 0xffffffffu; ++e) {
                    const uint32_t i = hid[n * K + e];
                    all += hw[n * K + e];
                    if (std::binary_search(own[n].begin(), own[n].end(), i)) mine += hw[n * K + e];
                    if (surface[n] != kAnySurface && cls[i] == surface[n]) same += hw[n * K + e];
                }
                // The median rule's depth: the Gaussian at which the weight drawn there reaches half.
                float dm = c.background_depth;
                double cum = 0;
                for (int e = 0; all > 1e-6 && e < K && hid[n * K + e] != 0xffffffffu; ++e) {
                    cum += hw[n * K + e];
                    if (cum >= 0.5 * all) {
                        dm = gaussian_depth(m, hid[n * K + e], basis_t);
                        break;
                    }
                }
                r.d_median[n * T + t] = dm;
                r.share[n * T + t] = all > 0 ? (float)(mine / all) : 0.f;
                if (surface[n] != kAnySurface) r.surface_share[n * T + t] = all > 0 ? (float)(same / all) : 0.f;
            }
        }
    }
    apply_occlusion(r, o.rule, o.margin, o.min_share, o.min_surface_share);
    return r;
}

}  // namespace vgr::eval
