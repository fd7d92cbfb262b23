// Owns: tests of `vgr synth` (src/eval/synth.hpp): determinism, validity of every seed, ground-truth tracks
// against the rendered frames and masks, depth order, substeps, the written layout read by `vgr prep`, and
// bad command lines (one line on stderr, non-zero exit, nothing written).
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <nlohmann/json.hpp>
#include <set>

#include "doctest/doctest.h"
#include "scratch_dir.hpp"
#include "eval/synth.hpp"
#include "eval/tracks.hpp"
#include "host/errors.hpp"
#include "io/image_io.hpp"
#include "io/npy.hpp"
#include "prep/prep.hpp"

using namespace vgr;
namespace fs = std::filesystem;

namespace {

eval::SynthOptions opts(const std::string& name, int W = 160, int H = 120, int T = 12, uint64_t seed = 1) {
    eval::SynthOptions o;
    o.name = name;
    o.width = W;
    o.height = H;
    o.frames = T;
    o.seed = seed;
    return o;
}

// Bilinear sample of channel c of an 8-bit RGB frame at (x, y), pixel centres at integers, in [0, 1].
double bilinear(const eval::SynthFrame& f, double x, double y, int c) {
    const int x0 = std::clamp((int)std::floor(x), 0, f.width - 2), y0 = std::clamp((int)std::floor(y), 0, f.height - 2);
    const double ax = std::clamp(x - x0, 0.0, 1.0), ay = std::clamp(y - y0, 0.0, 1.0);
    auto v = [&](int xx, int yy) { return f.rgb[((size_t)yy * f.width + xx) * 3 + c] / 255.0; };
    return (1 - ay) * ((1 - ax) * v(x0, y0) + ax * v(x0 + 1, y0)) + ay * ((1 - ax) * v(x0, y0 + 1) + ax * v(x0 + 1, y0 + 1));
}

// True when every pixel within `r` of the pixel nearest (x, y) is inside the frame and has mask id `id`.
bool clean(const eval::SynthFrame& f, double x, double y, int id, int r) {
    const int px = (int)std::lround(x), py = (int)std::lround(y);
    for (int dy = -r; dy <= r; ++dy)
        for (int dx = -r; dx <= r; ++dx) {
            const int xx = px + dx, yy = py + dy;
            if (xx < 0 || yy < 0 || xx >= f.width || yy >= f.height) return false;
            if (f.mask[(size_t)yy * f.width + xx] != id) return false;
        }
    return true;
}

std::vector<eval::SynthFrame> render_all(const eval::SynthScene& s) {
    std::vector<eval::SynthFrame> v;
    for (int i = 0; i < s.output_frames(); ++i) v.push_back(eval::render_synth_frame(s, i));
    return v;
}

// Mean absolute colour difference between each clean visible track point and its query, and the same for
// tracks displaced by (dx, dy) (a wrong ground truth). Returns {mean error, count}.
std::pair<double, int> track_colour_error(const eval::SynthScene& s, const std::vector<eval::SynthFrame>& frames,
                                          const eval::TrackSet& ts, const std::vector<int>& layer_of, double dx,
                                          double dy, double* worst = nullptr) {
    const int T = ts.frames;
    double sum = 0, w = 0;
    int n = 0;
    for (size_t k = 0; k < ts.size(); ++k) {
        const int q = (int)ts.queries[3 * k];
        const double qx = ts.queries[3 * k + 1], qy = ts.queries[3 * k + 2];
        const int id = s.layers[layer_of[k]].id;
        if (!clean(frames[q], qx, qy, id, 2)) continue;
        for (int t = 0; t < T; ++t) {
            if (ts.occluded[k * T + t]) continue;
            const double x = ts.xy[(k * T + t) * 2] + dx, y = ts.xy[(k * T + t) * 2 + 1] + dy;
            if (!clean(frames[t], x, y, id, 2)) continue;
            double e = 0;
            for (int c = 0; c < 3; ++c) e += std::abs(bilinear(frames[t], x, y, c) - bilinear(frames[q], qx, qy, c)) / 3;
            sum += e;
            w = std::max(w, e);
            ++n;
        }
    }
    if (worst) *worst = w;
    return {n ? sum / n : 0.0, n};
}

std::string slurp(const fs::path& p) {
    std::ifstream in(p, std::ios::binary);
    return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

// Every regular file under `dir` by relative path.
std::map<std::string, std::string> files_under(const fs::path& dir) {
    std::map<std::string, std::string> m;
    for (const auto& e : fs::recursive_directory_iterator(dir))
        if (e.is_regular_file()) m[fs::relative(e.path(), dir).string()] = slurp(e.path());
    return m;
}

int run_cli(const std::string& args, const fs::path& err) {
    const std::string cmd = std::string(VGR_CLI_PATH) + " synth " + args + " 2>" + err.string();
    return std::system(cmd.c_str());
}

}  // namespace

TEST_CASE("synth: every scene and seed is valid (objects visible, one enters, one leaves, objects occlude)") {
    for (const std::string name : {"layers", "pan", "cross"})
        for (uint64_t seed = 1; seed <= 8; ++seed) {
            INFO(name << " seed " << seed);
            const auto s = eval::make_synth_scene(opts(name, 160, 120, 12, seed));
            CHECK(s.attempts < 200);
            CHECK(s.layers.size() == (name == "layers" ? 4u : name == "cross" ? 3u : 1u));
            std::set<double> depths;
            for (const auto& L : s.layers) depths.insert(L.depth);
            CHECK(depths.size() == s.layers.size());  // distinct depths
            CHECK(*depths.rbegin() == s.layers[0].depth);  // the background is farthest
            std::vector<int> layer_of;
            const auto ts = eval::synth_tracks(s, &layer_of);
            CHECK(ts.size() >= 200);
            CHECK(ts.size() <= 420);
            for (size_t l = 1; l < s.layers.size(); ++l)
                CHECK(std::count(layer_of.begin(), layer_of.end(), (int)l) >= 30);
            // Every track is visible at its query, and the query is its first visible frame.
            for (size_t k = 0; k < ts.size(); ++k) {
                const int q = (int)ts.queries[3 * k];
                REQUIRE(ts.occluded[k * ts.frames + q] == 0);
                for (int t = 0; t < q; ++t) REQUIRE(ts.occluded[k * ts.frames + t] == 1);
                CHECK(ts.queries[3 * k + 1] == ts.xy[(k * ts.frames + q) * 2]);
            }
            if (name == "layers") {
                const auto first = eval::render_synth_frame(s, 0), last = eval::render_synth_frame(s, 11);
                for (const auto& L : s.layers) {
                    if (L.role == "enters") CHECK(std::count(first.mask.begin(), first.mask.end(), L.id) == 0);
                    if (L.role == "leaves") CHECK(std::count(last.mask.begin(), last.mask.end(), L.id) == 0);
                }
            }
        }
}

TEST_CASE("synth: the same seed renders the same frames and tracks, another seed different ones") {
    const auto a = eval::make_synth_scene(opts("layers", 96, 72, 6, 1));
    const auto b = eval::make_synth_scene(opts("layers", 96, 72, 6, 1));
    const auto c = eval::make_synth_scene(opts("layers", 96, 72, 6, 2));
    for (int i = 0; i < 6; ++i) {
        const auto fa = eval::render_synth_frame(a, i), fb = eval::render_synth_frame(b, i), fc = eval::render_synth_frame(c, i);
        CHECK(fa.rgb == fb.rgb);
        CHECK(fa.mask == fb.mask);
        CHECK(fa.depth == fb.depth);
        CHECK(fa.rgb != fc.rgb);
    }
    const auto ta = eval::synth_tracks(a), tb = eval::synth_tracks(b), tc = eval::synth_tracks(c);
    CHECK(ta.xy == tb.xy);
    CHECK(ta.occluded == tb.occluded);
    CHECK(ta.queries == tb.queries);
    CHECK(ta.xy != tc.xy);
}

TEST_CASE("synth: frames are anti-aliased and textured (not flat, not hard-edged)") {
    const auto s = eval::make_synth_scene(opts("layers", 160, 120, 12, 3));
    const auto f = eval::render_synth_frame(s, 6);
    // Rich texture: many distinct colours and a gradient everywhere.
    std::set<int> colours;
    for (size_t i = 0; i < f.mask.size(); ++i)
        colours.insert(f.rgb[3 * i] << 16 | f.rgb[3 * i + 1] << 8 | f.rgb[3 * i + 2]);
    CHECK(colours.size() > 2000);
    // At a mask edge, some pixel mixes the two sides: its colour differs from both clean neighbours' colours
    // by a part of their difference (the edge is blended over the 4x4 samples, not a hard step).
    int blended = 0;
    for (int y = 1; y < f.height - 1; ++y)
        for (int x = 1; x < f.width - 2; ++x) {
            const size_t i = (size_t)y * f.width + x;
            if (f.mask[i - 1] != f.mask[i + 2] && f.mask[i - 1] != 0 && f.mask[i + 2] == 0) {
                const int l = f.rgb[3 * (i - 1)], r = f.rgb[3 * (i + 2)], m0 = f.rgb[3 * i], m1 = f.rgb[3 * (i + 1)];
                if (std::abs(l - r) > 40) {
                    for (int m : {m0, m1})
                        if (std::abs(m - l) > 8 && std::abs(m - r) > 8 && (m - l) * (m - r) < 0) ++blended;
                }
            }
        }
    CHECK(blended >= 5);
}

TEST_CASE("synth: ground-truth tracks follow the texture from frame to frame") {
    for (const std::string name : {"layers", "cross", "pan"}) {
        INFO(name);
        const auto s = eval::make_synth_scene(opts(name, 160, 120, 12, 2));
        const auto frames = render_all(s);
        std::vector<int> layer_of;
        const auto ts = eval::synth_tracks(s, &layer_of);
        double worst = 0;
        const auto [err, n] = track_colour_error(s, frames, ts, layer_of, 0, 0, &worst);
        const auto [wrong, n2] = track_colour_error(s, frames, ts, layer_of, 2.0, -1.5);
        MESSAGE(name << ": mean colour error " << err << " (worst " << worst << ") over " << n
                     << " points; displaced tracks " << wrong);
        CHECK(n > 500);
        CHECK(err < 0.006);
        CHECK(worst < 0.03);
        CHECK(wrong > 4 * err);
        CHECK(wrong > 0.03);
    }
}

TEST_CASE("synth: the exact prior starts on its grid, follows the texture, and vgr prep imports it") {
    const auto s = eval::make_synth_scene(opts("layers", 160, 120, 12, 2));
    const auto frames = render_all(s);
    const auto prior = eval::synth_exact_prior(s, 8);
    REQUIRE(prior.size() == 12);
    double err_sum = 0, wrong_sum = 0;
    int n_sum = 0, occluded = 0, all = 0;
    for (const auto& tr : prior) {
        REQUIRE(tr.points == 20 * 15);
        REQUIRE(tr.rows.size() == (size_t)12 * tr.points * 4);
        const int q = tr.query_frame;
        // At its query frame each point is where the grid puts it, and visible.
        for (int n = 0; n < tr.points; ++n) {
            const float* r = &tr.rows[((size_t)q * tr.points + n) * 4];
            CHECK(r[0] == doctest::Approx(4 + 8 * (n % 20)).epsilon(1e-5));
            CHECK(r[1] == doctest::Approx(4 + 8 * (n / 20)).epsilon(1e-5));
            CHECK(r[2] < 0);
        }
        // As a TrackSet: the colour under every visible position is the query's (as the ground truth's is).
        eval::TrackSet ts;
        ts.resize(tr.points, 12);
        for (int n = 0; n < tr.points; ++n) {
            ts.queries[3 * n] = (float)q;
            ts.queries[3 * n + 1] = tr.rows[((size_t)q * tr.points + n) * 4];
            ts.queries[3 * n + 2] = tr.rows[((size_t)q * tr.points + n) * 4 + 1];
            for (int t = 0; t < 12; ++t) {
                const float* r = &tr.rows[((size_t)t * tr.points + n) * 4];
                ts.xy[((size_t)n * 12 + t) * 2] = r[0];
                ts.xy[((size_t)n * 12 + t) * 2 + 1] = r[1];
                ts.occluded[(size_t)n * 12 + t] = r[2] > 0;
                occluded += r[2] > 0, ++all;
            }
        }
        const auto [err, n] = track_colour_error(s, frames, ts, tr.layer, 0, 0);
        const auto [wrong, n2] = track_colour_error(s, frames, ts, tr.layer, 2.0, -1.5);
        err_sum += err * n, wrong_sum += wrong * n2, n_sum += n;
    }
    const double err = err_sum / n_sum;
    MESSAGE("exact prior: mean colour error " << err << " over " << n_sum << " points, displaced "
                                              << wrong_sum / n_sum << "; occluded " << occluded << " of " << all);
    CHECK(n_sum > 5000);
    CHECK(err < 0.006);
    CHECK(wrong_sum / n_sum > 4 * err);
    CHECK(occluded > all / 50);  // objects pass in front and points leave the frame
    CHECK(occluded < all / 2);

    auto d = test::scratch_dir("synth-exact");
    auto o = opts("layers", 48, 36, 4, 3);
    o.exact_prior = 6;
    eval::write_synth(o, (d / "a").string());
    CHECK(fs::exists(d / "a" / "bootstapir" / "3_0.npy"));
    prep::PrepOptions p;
    p.input = (d / "a").string();
    p.output = (d / "scene").string();
    p.quiet = true;
    prep::run_prep(p);
    std::ifstream sin(d / "scene" / "scene.json");
    const auto m = nlohmann::json::parse(sin);
    CHECK(m["priors"]["tracks"]["kind"] == "bootstapir");
    CHECK(m["priors"]["tracks"]["query_frames"].size() == 4);
    o.exact_prior = 300;
    CHECK_THROWS_WITH_AS(eval::write_synth(o, (d / "b").string()), doctest::Contains("--exact-prior must be in 1..256"),
                         InputError);
    CHECK(!fs::exists(d / "b"));
    fs::remove_all(d);
}

TEST_CASE("synth: occluded flags agree with the masks") {
    for (const std::string name : {"layers", "cross"}) {
        INFO(name);
        const auto s = eval::make_synth_scene(opts(name, 160, 120, 12, 4));
        const auto frames = render_all(s);
        std::vector<int> layer_of;
        const auto ts = eval::synth_tracks(s, &layer_of);
        const int T = ts.frames, W = s.options.width, H = s.options.height;
        int visible = 0, hidden_inside = 0, bad = 0;
        for (size_t k = 0; k < ts.size(); ++k) {
            const int id = s.layers[layer_of[k]].id;
            for (int t = 0; t < T; ++t) {
                const double x = ts.xy[(k * T + t) * 2], y = ts.xy[(k * T + t) * 2 + 1];
                const bool inside = x >= -0.5 && x < W - 0.5 && y >= -0.5 && y < H - 0.5;
                const int px = std::clamp((int)std::lround(x), 0, W - 1), py = std::clamp((int)std::lround(y), 0, H - 1);
                bool near_id = false, near_other = false;
                for (int dy = -1; dy <= 1; ++dy)
                    for (int dx = -1; dx <= 1; ++dx) {
                        const int xx = px + dx, yy = py + dy;
                        if (xx < 0 || yy < 0 || xx >= W || yy >= H) continue;
                        (frames[t].mask[(size_t)yy * W + xx] == id ? near_id : near_other) = true;
                    }
                if (!ts.occluded[k * T + t]) {
                    ++visible;
                    CHECK(inside);
                    if (!near_id) ++bad;  // visible: on a mask pixel of its layer, or next to one
                } else if (inside) {
                    ++hidden_inside;
                    if (!near_other) ++bad;  // occluded in the frame: some nearer layer shows next to it
                }
            }
        }
        CHECK(visible > 1000);
        CHECK(hidden_inside > 20);  // objects really occlude the background and each other
        CHECK(bad == 0);
    }
}

TEST_CASE("synth: in layers, tracks enter and leave the frame, and objects occlude each other") {
    const auto s = eval::make_synth_scene(opts("layers", 160, 120, 24, 1));
    std::vector<int> layer_of;
    const auto ts = eval::synth_tracks(s, &layer_of);
    const int T = ts.frames, W = s.options.width, H = s.options.height;
    int enter = 0, leave = 0, object_behind_object = 0;
    for (size_t k = 0; k < ts.size(); ++k) {
        auto outside = [&](int t) {
            const double x = ts.xy[(k * T + t) * 2], y = ts.xy[(k * T + t) * 2 + 1];
            return x < -0.5 || x >= W - 0.5 || y < -0.5 || y >= H - 0.5;
        };
        const auto& L = s.layers[layer_of[k]];
        if (outside(0) && !ts.occluded[k * T + T - 1]) ++enter;
        if (!ts.occluded[k * T] && outside(T - 1)) ++leave;
        if (L.id == 0) continue;
        for (int t = 0; t < T; ++t)
            if (ts.occluded[k * T + t] && !outside(t)) {
                const double x = ts.xy[(k * T + t) * 2], y = ts.xy[(k * T + t) * 2 + 1];
                const size_t f = s.front(x, y, s.u_of(t));
                CHECK(s.layers[f].depth < L.depth);
                if (f != 0) ++object_behind_object;
            }
    }
    CHECK(enter >= 10);
    CHECK(leave >= 10);
    CHECK(object_behind_object >= 1);
}

TEST_CASE("synth: depth maps and masks follow the layers' depth order") {
    const auto s = eval::make_synth_scene(opts("layers", 160, 120, 12, 5));
    const int W = s.options.width, H = s.options.height;
    int overlaps = 0;
    for (int i = 0; i < s.output_frames(); i += 3) {
        const auto f = eval::render_synth_frame(s, i);
        for (int y = 0; y < H; ++y)
            for (int x = 0; x < W; ++x) {
                const size_t idx = (size_t)y * W + x;
                const int id = f.mask[idx];
                REQUIRE(id < (int)s.layers.size());
                CHECK(f.depth[idx] == (float)s.layers[id].depth);
                // Every layer covering the pixel centre is at least as far as the one shown.
                int covering = 0;
                for (size_t l = 0; l < s.layers.size(); ++l) {
                    const auto p = s.pose(l, s.u_of(i)).to_layer(x, y);
                    if (!s.layers[l].covers(p[0], p[1])) continue;
                    ++covering;
                    CHECK(f.depth[idx] <= (float)s.layers[l].depth);
                }
                overlaps += covering >= 3 ? 1 : 0;  // background and two objects
            }
    }
    CHECK(overlaps > 0);
}

TEST_CASE("synth: substeps render the in-between frames of the same clip") {
    auto o1 = opts("cross", 96, 72, 5, 3), o3 = o1;
    o3.substeps = 3;
    const auto a = eval::make_synth_scene(o1), b = eval::make_synth_scene(o3);
    REQUIRE(b.output_frames() == 13);
    for (int k = 0; k < 5; ++k) {
        const auto fa = eval::render_synth_frame(a, k), fb = eval::render_synth_frame(b, 3 * k);
        CHECK(fa.rgb == fb.rgb);
        CHECK(fa.mask == fb.mask);
    }
    // An in-between frame lies between its neighbours: its tracks are at the mean of theirs within the
    // curvature of the smooth motion.
    const auto tb = eval::synth_tracks(b);
    const int T = tb.frames;
    double worst = 0;
    for (size_t k = 0; k < tb.size(); ++k)
        for (int t = 1; t + 1 < T; ++t)
            for (int c = 0; c < 2; ++c) {
                const double mid = 0.5 * (tb.xy[(k * T + t - 1) * 2 + c] + tb.xy[(k * T + t + 1) * 2 + c]);
                worst = std::max(worst, std::abs(tb.xy[(k * T + t) * 2 + c] - mid));
            }
    CHECK(worst < 0.5);
    CHECK(eval::render_synth_frame(b, 1).rgb != eval::render_synth_frame(b, 0).rgb);
}

TEST_CASE("synth: bad options give one-line InputErrors") {
    auto expect = [](eval::SynthOptions o, const std::string& needle) {
        try {
            eval::make_synth_scene(o);
            FAIL("expected an error containing " << needle);
        } catch (const InputError& e) {
            const std::string m = e.what();
            INFO(m);
            CHECK(m.find(needle) != std::string::npos);
            CHECK(m.find('\n') == std::string::npos);
        }
    };
    expect(opts("nope"), "layers, pan, cross");
    expect(opts("layers", 8, 120), "--size");
    expect(opts("layers", 160, 120, 1), "--frames");
    auto o = opts("layers");
    o.substeps = 0;
    expect(o, "--substeps");
}

// The tests below write folders, so they need gt_tracks.npz (eval::write_tracks_npz).

TEST_CASE("synth: the written folder is deterministic per seed and vgr prep reads it") {
    auto d = test::scratch_dir("synth-write");
    auto o = opts("layers", 96, 72, 6, 7);
    eval::write_synth(o, (d / "a").string());
    eval::write_synth(o, (d / "b").string());
    o.seed = 8;
    eval::write_synth(o, (d / "c").string());
    const auto fa = files_under(d / "a"), fb = files_under(d / "b"), fc = files_under(d / "c");
    CHECK(fa.size() == 6 * 3 + 2);
    CHECK(fa == fb);
    CHECK(fa.at("images/00000.png") != fc.at("images/00000.png"));
    for (const char* f : {"images/00005.png", "masks/00005.png", "marigold/depth_npy/00005.npy", "gt_tracks.npz", "synth.json"})
        CHECK(fa.count(f) == 1);
    // Nothing but the folders themselves beside them.
    for (const auto& e : fs::directory_iterator(d)) CHECK(e.path().filename().string().find(".tmp-") == std::string::npos);

    std::ifstream in(d / "a" / "synth.json");
    const auto j = nlohmann::json::parse(in);
    CHECK(j["name"] == "layers");
    CHECK(j["seed"] == 7);
    CHECK(j["frames"] == 6);
    CHECK(j["substeps"] == 1);
    CHECK(j["layers"].size() == 4);
    int sum = 0;
    for (const auto& L : j["layers"]) sum += L["tracks"].get<int>();
    CHECK(sum == j["tracks"].get<int>());

    const auto ts = eval::read_tracks_npz((d / "a" / "gt_tracks.npz").string());
    const auto want = eval::synth_tracks(eval::make_synth_scene(opts("layers", 96, 72, 6, 7)));
    CHECK(ts.size() == want.size());
    CHECK(ts.frames == 6);
    CHECK(ts.xy == want.xy);
    CHECK(ts.occluded == want.occluded);
    CHECK(ts.queries == want.queries);
    auto mask = io::read_image((d / "a" / "masks" / "00000.png").string(), true);
    CHECK(mask.channels == 1);
    auto depth = io::read_npy((d / "a" / "marigold" / "depth_npy" / "00000.npy").string());
    CHECK(depth.shape == std::vector<size_t>{72, 96});

    prep::PrepOptions p;
    p.input = (d / "a").string();
    p.output = (d / "scene").string();
    p.compute_tracks = false;
    p.quiet = true;
    prep::run_prep(p);
    std::ifstream sin(d / "scene" / "scene.json");
    const auto m = nlohmann::json::parse(sin);
    CHECK(m["source"]["kind"] == "vgr-layout");
    CHECK(m["frames"] == 6);
    CHECK(m["priors"].contains("depth"));
    CHECK(m["priors"]["masks"]["objects"].get<int>() >= 2);
    fs::remove_all(d);
}

TEST_CASE("synth: the vgr command writes a clip, bad arguments give one line on stderr and write nothing") {
    auto d = test::scratch_dir("synth-cli");
    CHECK(run_cli("pan -o " + (d / "pan").string() + " --size 64x48 --frames 3 --seed 5 --substeps 2 -q", d / "err.txt") == 0);
    CHECK(slurp(d / "err.txt").empty());
    CHECK(fs::exists(d / "pan" / "images" / "00004.png"));
    CHECK_FALSE(fs::exists(d / "pan" / "images" / "00005.png"));
    {
        std::ifstream in(d / "pan" / "synth.json");
        const auto j = nlohmann::json::parse(in);
        CHECK(j["substeps"] == 2);
        CHECK(j["frames"] == 5);
        CHECK(j["clip_frames"] == 3);
    }
    fs::create_directories(d / "full");
    std::ofstream(d / "full" / "x.txt") << "x";
    struct Bad {
        std::string args, needle;
    };
    const std::vector<Bad> bad = {
        {"nosuch -o " + (d / "o1").string(), "layers, pan, cross"},
        {"layers -o " + (d / "o2").string() + " --size 12x", "--size"},
        {"layers -o " + (d / "o3").string() + " --size 8x8", "--size"},
        {"layers -o " + (d / "o4").string() + " --frames 1", "--frames"},
        {"layers -o " + (d / "full").string(), "not empty"},
    };
    for (const auto& b : bad) {
        INFO(b.args);
        CHECK(run_cli(b.args, d / "err.txt") != 0);
        const std::string err = slurp(d / "err.txt");
        CHECK(err.rfind("vgr: error: ", 0) == 0);
        CHECK(std::count(err.begin(), err.end(), '\n') == 1);
        CHECK(err.find(b.needle) != std::string::npos);
    }
    for (const char* o : {"o1", "o2", "o3", "o4"}) CHECK_FALSE(fs::exists(d / o));
    CHECK(files_under(d / "full").size() == 1);
    for (const auto& e : fs::directory_iterator(d)) CHECK(e.path().filename().string().find(".tmp-") == std::string::npos);
    fs::remove_all(d);
}
