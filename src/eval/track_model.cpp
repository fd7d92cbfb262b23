// Owns: the implementation of track_model.hpp — the read-out renders (positions of K target frames as
// render channels at each query frame), the per-frame depth renders for occlusion, and the decision rule.
#include "eval/track_model.hpp"

#include <algorithm>
#include <cmath>
#include <map>
#include <memory>

#include "host/errors.hpp"
#include "vgr/splat.hpp"

namespace vgr::eval {

const char* occlusion_rule_name(OcclusionRule r) { return r == OcclusionRule::Alpha ? "alpha" : "background"; }

namespace {

// A render view of the model's arrays with another extras buffer.
GaussianBuffers view_with_extras(const GaussianBuffers& g, Buffer<float>& extras) {
    GaussianBuffers v;
    v.count = g.count;
    v.means = g.means.share();
    v.quats = g.quats.share();
    v.log_scales = g.log_scales.share();
    v.opacity_logits = g.opacity_logits.share();
    v.colors = g.colors.share();
    v.pos_coefs = g.pos_coefs.share();
    v.rot_coefs = g.rot_coefs.share();
    v.extras = extras.share();
    return v;
}

// 98th minus 2nd percentile of the Gaussians' depths over the clip (a sample of Gaussians and frames).
float depth_span(const HostModel& m) {
    const ModelConfig& c = m.config;
    const int NB = c.nb();
    std::vector<float> z;
    const size_t step = std::max<size_t>(1, m.count / 4000);
    const int tstep = std::max(1, c.frames / 8);
    for (int t = 0; t < c.frames; t += tstep) {
        const auto b = trajectory_basis(c.P, c.L, c.tau(t));
        for (size_t i = 0; i < m.count; i += step) {
            double v = m.means[3 * i + 2];
            for (int j = 0; j < NB; ++j) v += b[j] * m.pos_coefs[(i * NB + j) * 3 + 2];
            z.push_back((float)v);
        }
    }
    if (z.empty()) return 0.f;
    std::sort(z.begin(), z.end());
    return z[(size_t)(0.98 * (z.size() - 1))] - z[(size_t)(0.02 * (z.size() - 1))];
}

}  // namespace

void apply_occlusion(TrackReadout& r, OcclusionRule rule, float margin) {
    TrackSet& s = r.tracks;
    const int T = s.frames;
    const float eps = margin * std::max(r.depth_span, 1e-6f);
    const auto& d = rule == OcclusionRule::Alpha ? r.d_alpha : r.d_background;
    for (size_t n = 0; n < s.size(); ++n)
        for (int t = 0; t < T; ++t) {
            const size_t k = n * T + t;
            const float x = s.xy[2 * k], y = s.xy[2 * k + 1];
            const bool outside = !(x >= -0.5f && y >= -0.5f && x < s.width - 0.5f && y < s.height - 0.5f);
            const bool behind = r.z[k] > d[k] + eps;
            s.occluded[k] = (outside || behind) && t != (int)s.queries[3 * n] ? 1 : 0;
        }
}

TrackReadout track_model(Runtime& rt, const HostModel& m, const TrackSet& q, const TrackOptions& o,
                         std::vector<std::vector<float>>* frames_out) {
    const ModelConfig& c = m.config;
    const int T = c.frames, W = c.width, H = c.height, NB = c.nb();
    if (m.count == 0) throw InputError("the model holds no Gaussian to track");
    check_queries(q, T, W, H, "queries");
    const int K = std::max(1, std::min(o.chunk, T));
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
    r.support.assign(N, 0.f);
    r.depth_span = depth_span(m);

    const GaussianBuffers g = upload_model(rt, m, m.count);
    const std::string traj = "-DTRAJ_P=" + std::to_string(c.P) + " -DTRAJ_L=" + std::to_string(c.L);
    Kernel k_pos = rt.kernel("track/track.cl", "track_positions", traj);
    Kernel k_sample = rt.kernel("track/track.cl", "track_sample");
    const size_t wg = std::min<size_t>(64, rt.device().max_work_group_size);
    SplatCamera cam;
    cam.bg = {c.background[0], c.background[1], c.background[2]};
    cam.bg_depth = c.background_depth;

    // 1. Read-out renders: for each query frame and each chunk of K target frames.
    {
        SplatConfig sc;
        sc.width = W;
        sc.height = H;
        sc.P = c.P;
        sc.L = c.L;
        sc.C = 3 * K;
        SplatEngine engine(rt, sc);
        auto extras = rt.alloc<float>(m.count * 3 * K, "track.positions");
        const GaussianBuffers view = view_with_extras(g, extras);
        auto basis = rt.alloc<float>((size_t)K * std::max(NB, 1), "track.basis");
        std::map<int, std::vector<size_t>> by_frame;
        for (size_t n = 0; n < N; ++n) by_frame[(int)q.queries[3 * n]].push_back(n);
        for (const auto& [tq, rows] : by_frame) {
            std::vector<float> pts;
            for (size_t n : rows) pts.insert(pts.end(), {q.queries[3 * n + 1], q.queries[3 * n + 2]});
            auto dpts = rt.upload(pts, "track.queries");
            auto samples = rt.alloc<float>(rows.size() * (3 * K + 1), "track.samples");
            for (int t0 = 0; t0 < T; t0 += K) {
                std::vector<float> b((size_t)K * std::max(NB, 1), 0.f);
                for (int k = 0; k < K; ++k) {
                    const auto bk = trajectory_basis(c.P, c.L, c.tau(std::min(t0 + k, T - 1)));
                    for (int j = 0; j < NB; ++j) b[(size_t)k * NB + j] = (float)bk[j];
                }
                rt.write(basis, b);
                k_pos.args((uint32_t)m.count, K, W, H, g.means, g.pos_coefs, basis, extras);
                rt.launch(k_pos, Range(round_up(m.count, wg)), Range(wg));
                engine.forward(view, cam, (float)c.tau(tq));
                k_sample.args((uint32_t)rows.size(), 3 * K, W, H, dpts, engine.extras(), engine.alpha(), samples);
                rt.launch(k_sample, Range(round_up(rows.size(), wg)), Range(wg));
                const auto s = rt.read(samples);
                for (size_t i = 0; i < rows.size(); ++i) {
                    const size_t n = rows[i];
                    const float* v = &s[i * (3 * K + 1)];
                    const float a = v[3 * K];
                    r.support[n] = a;
                    const float inv = a > 1e-6f ? 1.f / a : 0.f;
                    for (int k = 0; k < K && t0 + k < T; ++k) {
                        const size_t e = n * T + t0 + k;
                        if (inv > 0) {
                            r.tracks.xy[2 * e] = v[3 * k] * inv;
                            r.tracks.xy[2 * e + 1] = v[3 * k + 1] * inv;
                            r.z[e] = v[3 * k + 2] * inv;
                        } else {  // nothing drawn at the query: the point stays where it was queried
                            r.tracks.xy[2 * e] = q.queries[3 * n + 1];
                            r.tracks.xy[2 * e + 1] = q.queries[3 * n + 2];
                            r.z[e] = c.background_depth;
                        }
                    }
                }
            }
            // The query frame itself holds the query exactly; with `displacement`, every frame is shifted by
            // the offset between the query and the blended centre there.
            for (size_t n : rows) {
                const size_t e = n * T + tq;
                const float ox = o.displacement ? q.queries[3 * n + 1] - r.tracks.xy[2 * e] : 0.f;
                const float oy = o.displacement ? q.queries[3 * n + 2] - r.tracks.xy[2 * e + 1] : 0.f;
                for (int t = 0; t < T; ++t) {
                    r.tracks.xy[2 * (n * T + t)] += ox;
                    r.tracks.xy[2 * (n * T + t) + 1] += oy;
                }
                r.tracks.xy[2 * e] = q.queries[3 * n + 1];
                r.tracks.xy[2 * e + 1] = q.queries[3 * n + 2];
            }
        }
    }

    // 2. Depth at every frame, sampled at every tracked position.
    {
        SplatConfig sc;
        sc.width = W;
        sc.height = H;
        sc.P = c.P;
        sc.L = c.L;
        sc.C = 0;
        SplatEngine engine(rt, sc);
        auto none = rt.alloc<float>(1, "track.no_extras");
        const GaussianBuffers view = view_with_extras(g, none);
        auto pts = rt.alloc<float>(std::max<size_t>(N, 1) * 2, "track.points");
        auto s_depth = rt.alloc<float>(std::max<size_t>(N, 1) * 2, "track.depth_samples");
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
        }
    }
    apply_occlusion(r, o.rule, o.margin);
    return r;
}

}  // namespace vgr::eval
