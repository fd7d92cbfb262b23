// Owns: the implementation of evaluate.hpp.
#include "eval/evaluate.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <initializer_list>

#include "eval/tapvid.hpp"
#include "host/errors.hpp"
#include "train/image_loss.hpp"
#include "vgr/splat.hpp"

namespace vgr::eval {
namespace fs = std::filesystem;

std::string scene_gt_tracks(const std::string& scene_dir) {
    std::error_code ec;
    std::ifstream in(fs::path(scene_dir) / "scene.json");
    if (!in) return {};
    try {
        const auto j = nlohmann::json::parse(in);
        const fs::path src = j.at("source").at("path").get<std::string>();
        if (fs::is_regular_file(src / "gt_tracks.npz", ec)) return (src / "gt_tracks.npz").string();
    } catch (const std::exception&) {
    }
    return {};
}

TrackSet prior_track(const Scene& s, const TrackSet& q) {
    if (!s.has_tracks()) throw InputError("--baseline prior: the scene has no motion prior (tracks)");
    const int T = s.frames, np = s.track_points;
    TrackSet out = q;
    out.frames = T;
    out.resize(q.size(), T);
    out.queries = q.queries;
    for (size_t n = 0; n < q.size(); ++n) {
        const int tq = (int)q.queries[3 * n];
        const float x = q.queries[3 * n + 1], y = q.queries[3 * n + 2];
        auto it = s.tracks.lower_bound(tq);
        if (it == s.tracks.end() || (it != s.tracks.begin() && it->first - tq > tq - std::prev(it)->first)) it = std::prev(it);
        const auto& tr = it->second;
        auto at = [&](int t, int j) { return &tr[((size_t)t * np + j) * 4]; };
        int vis = 0;
        // The prior's points as they are at the query's own frame (their tracks come from query frame qf).
        for (int j = 0; j < np; ++j) vis += at(tq, j)[2] > 0.5f;
        const float spacing = std::sqrt((float)s.width * s.height / std::max(vis, 1));
        std::vector<std::pair<float, int>> near;
        for (int j = 0; j < np; ++j) {
            const float* d = at(tq, j);
            if (d[2] <= 0.5f) continue;
            const float dist = std::hypot(d[0] - x, d[1] - y);
            if (dist <= 2 * spacing) near.emplace_back(dist, j);
        }
        std::sort(near.begin(), near.end());
        if (near.size() > 4) near.resize(4);
        for (int t = 0; t < T; ++t) {
            const size_t k = n * T + t;
            double wx = 0, wy = 0, ws = 0, wo = 0;
            for (auto [dist, j] : near) {
                const double w = 1.0 / (dist + 0.5);
                wx += w * (at(t, j)[0] - at(tq, j)[0]);
                wy += w * (at(t, j)[1] - at(tq, j)[1]);
                wo += w * (at(t, j)[2] > 0.5f ? 0.0 : 1.0);
                ws += w;
            }
            out.xy[2 * k] = x + (ws > 0 ? (float)(wx / ws) : 0.f);
            out.xy[2 * k + 1] = y + (ws > 0 ? (float)(wy / ws) : 0.f);
            const float px = out.xy[2 * k], py = out.xy[2 * k + 1];
            const bool outside = !(px >= -0.5f && py >= -0.5f && px < s.width - 0.5f && py < s.height - 0.5f);
            out.occluded[k] = t != tq && (outside || (ws > 0 && wo > 0.5 * ws)) ? 1 : 0;
        }
    }
    return out;
}

namespace {

nlohmann::json metrics_json(const TapVidMetrics& m) {
    return {{"aj", m.aj}, {"delta_avg", m.delta_avg}, {"oa", m.oa}, {"jaccard", m.jaccard}, {"within", m.within},
            {"median_error", m.median_error}, {"queries", m.queries}, {"scored", m.scored}};
}

std::vector<std::vector<uint8_t>> grey_frames(const Scene& s) {
    const size_t hw = (size_t)s.width * s.height;
    std::vector<std::vector<uint8_t>> g(s.frames, std::vector<uint8_t>(hw));
    for (int t = 0; t < s.frames; ++t)
        for (size_t p = 0; p < hw; ++p) {
            const float* im = s.images[t].data();
            const double v = 0.299 * im[p] + 0.587 * im[hw + p] + 0.114 * im[2 * hw + p];
            g[t][p] = (uint8_t)std::lround(std::clamp(v, 0.0, 1.0) * 255.0);
        }
    return g;
}

// The read-out with each extra occlusion test vgr eval reports beside its own (docs/evaluation.md): the
// share test at each S of `shares` as PREFIX "share_S", the surface-share test at each S of `surfaces` as
// PREFIX "surface_S" (S with two decimals), under the read-out's rule and margin; score(name, readout).
template <class Score>
void score_occlusion_variants(const TrackReadout& r, const TrackOptions& t, const std::string& prefix,
                              std::initializer_list<float> shares, std::initializer_list<float> surfaces,
                              Score&& score) {
    auto one = [&](const char* test, float share, float surface) {
        TrackReadout rr = r;
        apply_occlusion(rr, t.rule, t.margin, share, surface);
        char name[32];
        std::snprintf(name, sizeof name, "%s_%.2f", test, share > 0.f ? share : surface);
        score(prefix + name, rr);
    };
    for (float ms : shares) one("share", ms, 0.f);
    for (float ms : surfaces) one("surface", 0.f, ms);
}

}  // namespace

nlohmann::json evaluate_model(Runtime& rt, const HostModel& m, const Scene* scene, const EvalOptions& o) {
    const ModelConfig& c = m.config;
    const int W = c.width, H = c.height, T = c.frames;
    const size_t hw = (size_t)W * H;
    auto say = [&](const std::string& s) {
        if (!o.quiet) std::fprintf(stderr, "eval: %s\n", s.c_str());
    };
    if (scene && (scene->width != W || scene->height != H || scene->frames != T))
        throw InputError("the scene (" + std::to_string(scene->width) + "x" + std::to_string(scene->height) + ", " +
                         std::to_string(scene->frames) + " frames) does not match the model (" + std::to_string(W) + "x" +
                         std::to_string(H) + ", " + std::to_string(T) + " frames)");
    // The ground truth is read and checked before anything is computed.
    std::string gt_path = o.gt_tracks;
    if (gt_path.empty() && scene) gt_path = scene_gt_tracks(scene->dir);
    TrackSet gt;
    if (!gt_path.empty()) {
        gt = read_tracks_npz(gt_path);
        if (!gt.has_tracks()) throw InputError(gt_path + ": holds queries but no ground-truth tracks");
        if (gt.frames != T)
            throw InputError(gt_path + ": ground truth has " + std::to_string(gt.frames) + " frames, the model " + std::to_string(T));
        if (gt.width <= 0 || gt.height <= 0) {
            gt.width = W;
            gt.height = H;
        }
        if (gt.width != W || gt.height != H) gt = gt.scaled(W, H);
        if ((o.baseline_lk || o.baseline_prior) && !scene) throw InputError("--baseline needs the scene (--scene)");
    }
    nlohmann::json out = {{"device", rt.device().name}, {"platform", rt.device().platform_name}, {"frames", T},
                          {"width", W}, {"height", H}, {"gaussians", m.count},
                          {"occlusion_rule", occlusion_rule_name(o.track.rule)}, {"occlusion_margin", o.track.margin},
                          {"blend", blend_name(o.track.blend)}, {"blend_trim", o.track.trim}};
    const GaussianBuffers g = upload_model(rt, m, std::max<size_t>(m.count, 1));
    SplatCamera cam;
    cam.bg = {c.background[0], c.background[1], c.background[2]};
    cam.bg_depth = c.background_depth;

    // Image quality, and label IoU from the same renders.
    if (scene) {
        SplatConfig sc;
        sc.width = W;
        sc.height = H;
        use_basis(sc, c);
        sc.C = c.attributes();
        SplatEngine engine(rt, sc);
        ImageLoss il(rt, W, H);
        const bool labels = c.labels > 0 && scene->objects > 0;
        const int K = labels ? std::min(c.labels, scene->objects) : 0;
        std::vector<double> inter(K, 0), uni(K, 0);
        nlohmann::json per = nlohmann::json::array();
        double psnr = 0, ssim = 0;
        for (int t = 0; t < T; ++t) {
            engine.forward(g, cam, (float)c.tau(t));
            auto target = rt.upload(scene->images[t], "eval.frame");
            il.evaluate(engine.color(), target);
            const auto terms = rt.read(il.terms());
            const double p = psnr_from_mse(terms[2]);
            psnr += p;
            ssim += terms[1];
            per.push_back({{"t", t}, {"psnr", p}, {"ssim", terms[1]}});
            if (labels) {
                const auto ex = rt.read(engine.extras());
                for (int k = 0; k < K; ++k)
                    for (size_t px = 0; px < hw; ++px) {
                        // Attribute channels blend with background 0; a label is on where it passes 0.5 (METHOD.md).
                        const bool pr = ex[(size_t)k * hw + px] > 0.5f;
                        const bool gt = scene->label_ids[t][px] == k + 1;
                        inter[k] += pr && gt;
                        uni[k] += pr || gt;
                    }
            }
        }
        out["image"] = {{"psnr", psnr / T}, {"ssim", ssim / T}, {"per_frame", per}};
        say("PSNR " + std::to_string(psnr / T) + " dB, SSIM " + std::to_string(ssim / T));
        if (labels) {
            nlohmann::json objs = nlohmann::json::array();
            double mean = 0;
            for (int k = 0; k < K; ++k) {
                const double iou = uni[k] > 0 ? inter[k] / uni[k] : 1.0;
                mean += iou;
                objs.push_back({{"object", k + 1}, {"iou", iou}});
            }
            out["labels"] = {{"iou", mean / K}, {"per_object", objs}};
            say("label IoU " + std::to_string(mean / K));
        }
    }

    std::vector<std::vector<uint8_t>> grey;  // the scene's frames for the Lucas-Kanade baseline
    // Tracking against ground truth.
    if (!gt_path.empty()) {
        nlohmann::json tj = {{"ground_truth", fs::absolute(gt_path).string()}, {"tracks", gt.size()}};
        if (o.baseline_lk) {
            grey = grey_frames(*scene);
        }
        for (QueryMode mode : {QueryMode::First, QueryMode::Strided}) {
            const TrackSet q = tapvid_queries(gt, mode);
            TrackSet qonly = q;
            qonly.xy.clear();
            qonly.occluded.clear();
            TrackReadout r = track_model(rt, m, qonly, o.track);
            nlohmann::json mj;
            auto model_m = tapvid_metrics(q, r.tracks, mode);
            mj["model"] = metrics_json(model_m);
            // Every occlusion rule, for the record (docs/tracking.md).
            nlohmann::json rules;
            for (OcclusionRule rule : kOcclusionRules) {
                TrackReadout rr = r;
                apply_occlusion(rr, rule, o.track.margin);
                const auto mm = tapvid_metrics(q, rr.tracks, mode);
                rules[occlusion_rule_name(rule)] = {{"aj", mm.aj}, {"oa", mm.oa}};
            }
            score_occlusion_variants(r, o.track, "", {0.02f, 0.05f, 0.1f, 0.2f}, {0.25f, 0.5f},
                                     [&](const std::string& name, const TrackReadout& rr) {
                                         const auto mm = tapvid_metrics(q, rr.tracks, mode);
                                         rules[name] = {{"aj", mm.aj}, {"oa", mm.oa}};
                                     });
            TrackReadout never = r;
            apply_occlusion(never, o.track.rule, 1e30f);
            {
                const auto mm = tapvid_metrics(q, never.tracks, mode);
                rules["never_occluded_inside_image"] = {{"aj", mm.aj}, {"oa", mm.oa}};
            }
            mj["model"]["occlusion_rules"] = rules;
            say(std::string(query_mode_name(mode)) + ": model AJ " + std::to_string(model_m.aj) + " delta_avg " +
                std::to_string(model_m.delta_avg) + " OA " + std::to_string(model_m.oa) + " median error " +
                std::to_string(model_m.median_error) + " px");
            if (o.baseline_lk) {
                const auto lk = lk_track(grey, W, H, qonly);
                const auto lm = tapvid_metrics(q, lk, mode);
                mj["lk"] = metrics_json(lm);
                say(std::string(query_mode_name(mode)) + ": LK    AJ " + std::to_string(lm.aj) + " delta_avg " +
                    std::to_string(lm.delta_avg) + " OA " + std::to_string(lm.oa));
            }
            if (o.baseline_prior) {
                const auto pm = tapvid_metrics(q, prior_track(*scene, qonly), mode);
                mj["prior"] = metrics_json(pm);
                say(std::string(query_mode_name(mode)) + ": prior AJ " + std::to_string(pm.aj) + " delta_avg " +
                    std::to_string(pm.delta_avg) + " OA " + std::to_string(pm.oa));
            }
            tj[query_mode_name(mode)] = mj;
        }
        out["tracking"] = tj;
    }

    // Mask adherence (any clip with masks).
    if (scene && scene->objects > 0) {
        const auto& ids = scene->label_ids;
        TrackSet q;
        q.frames = T;
        q.width = W;
        q.height = H;
        const int step = std::max(2, std::min(W, H) / 40);
        const int qstride = std::max(1, T / 4);
        for (int t = 0; t < T; t += qstride)
            for (int y = step / 2; y < H; y += step)
                for (int x = step / 2; x < W; x += step)
                    if (ids[t][(size_t)y * W + x] > 0) q.queries.insert(q.queries.end(), {(float)t, (float)x, (float)y});
        if (q.size() > 0) {
            TrackReadout r = track_model(rt, m, q, o.track);
            const double ma = mask_adherence(r.tracks, ids, W, H);
            nlohmann::json aj = {{"queries", q.size()}, {"model", ma}};
            // Every occlusion rule at the same margin (the pairs a rule leaves visible are those scored).
            for (OcclusionRule rule : kOcclusionRules) {
                TrackReadout rr = r;
                apply_occlusion(rr, rule, o.track.margin);
                aj[std::string("model_rule_") + occlusion_rule_name(rule)] = mask_adherence(rr.tracks, ids, W, H);
            }
            score_occlusion_variants(r, o.track, "model_", {0.05f, 0.1f, 0.2f}, {0.25f, 0.5f},
                                     [&](const std::string& name, const TrackReadout& rr) {
                                         aj[name] = mask_adherence(rr.tracks, ids, W, H);
                                     });
            say("mask adherence " + std::to_string(ma) + " (" + std::to_string(q.size()) + " queries)");
            if (o.baseline_lk) {
                if (grey.empty()) grey = grey_frames(*scene);
                aj["lk"] = mask_adherence(lk_track(grey, W, H, q), ids, W, H);
            }
            if (o.baseline_prior && scene->has_tracks()) aj["prior"] = mask_adherence(prior_track(*scene, q), ids, W, H);
            out["mask_adherence"] = aj;
        }
    }
    return out;
}

}  // namespace vgr::eval
