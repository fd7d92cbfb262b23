// Owns: the synthetic scenes of synth.hpp — drawing layers and motions from the seed (with validity checks
// and deterministic redraws), supersampled rendering, exact ground-truth tracks, and the atomic folder write.
#include "eval/synth.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <numeric>
#include <unistd.h>

#include "host/errors.hpp"
#include "io/image_io.hpp"
#include "io/atomic_file.hpp"
#include "io/npy.hpp"
#include "io/paths.hpp"

namespace vgr::eval {
namespace fs = std::filesystem;

namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr int kSamples = 4;          // supersampling: kSamples x kSamples per pixel
constexpr int kCheckTimes = 21;      // clip times u = j / 20 used for the validity checks and the areas
constexpr int kTargetTracks = 300;   // about this many tracks in all
constexpr int kMinObjectTracks = 30;

// SplitMix64: the same numbers on every platform (std:: distributions are implementation-defined).
struct Rng {
    uint64_t s;
    explicit Rng(uint64_t seed) : s(seed * 0x9E3779B97F4A7C15ull ^ 0xD1B54A32D192ED03ull) {}
    uint64_t next() {
        uint64_t z = (s += 0x9E3779B97F4A7C15ull);
        z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
        z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
        return z ^ (z >> 31);
    }
    double uni() { return (double)(next() >> 11) * 0x1p-53; }
    double uni(double a, double b) { return a + (b - a) * uni(); }
    int pick(int n) { return (int)(uni() * n) % n; }
    double sign() { return uni() < 0.5 ? -1.0 : 1.0; }
    template <class T>
    void shuffle(std::vector<T>& v) {
        for (size_t i = v.size(); i > 1; --i) std::swap(v[i - 1], v[(size_t)pick((int)i)]);
    }
};

std::array<double, 3> hsv(double h, double s, double v) {
    h = (h - std::floor(h)) * 6.0;
    const int i = (int)h % 6;
    const double f = h - std::floor(h), p = v * (1 - s), q = v * (1 - s * f), t = v * (1 - s * (1 - f));
    switch (i) {
        case 0: return {v, t, p};
        case 1: return {q, v, p};
        case 2: return {p, v, t};
        case 3: return {p, q, v};
        case 4: return {t, p, v};
        default: return {v, p, q};
    }
}

// Waves with wavelengths log-uniform in [lmin, lmax] layer units and random directions and colours; the
// per-channel amplitudes sum to at most `amp` * 1.3.
SynthTexture make_texture(Rng& r, std::array<double, 3> base, int waves, double amp, double lmin, double lmax) {
    SynthTexture t;
    t.base = base;
    for (int j = 0; j < waves; ++j) {
        SynthTexture::Wave w;
        const double lambda = lmin * std::pow(lmax / lmin, r.uni());
        const double dir = kPi * (j + r.uni(-0.3, 0.3)) / waves;  // orientations spread over the half circle
        w.k = {2 * kPi / lambda * std::cos(dir), 2 * kPi / lambda * std::sin(dir)};
        w.phase = r.uni(0, 2 * kPi);
        const double a = amp / waves * r.uni(0.7, 1.3);
        // Alternate luminance-like waves (all channels one sign) with colour waves.
        std::array<double, 3> c;
        double m = 0;
        for (auto& ci : c) {
            ci = (j % 2 == 0) ? r.uni(0.5, 1.0) : r.uni(-1, 1);
            m = std::max(m, std::abs(ci));
        }
        for (int i = 0; i < 3; ++i) w.colour[i] = a * c[i] / std::max(m, 1e-6);
        t.waves.push_back(w);
    }
    return t;
}

SynthCurve fixed(double v0, double v1 = 0) {
    SynthCurve c;
    c.start = c.end = {v0, v1};
    return c;
}


// A point `margin` beyond the given side of the W x H image, at a random place along it (middle 50%).
std::array<double, 2> beyond(Rng& r, int side, double margin, int W, int H) {
    switch (side) {
        case 0: return {-0.5 - margin, r.uni(0.25, 0.75) * H};
        case 1: return {W - 0.5 + margin, r.uni(0.25, 0.75) * H};
        case 2: return {r.uni(0.25, 0.75) * W, -0.5 - margin};
        default: return {r.uni(0.25, 0.75) * W, H - 0.5 + margin};
    }
}

std::array<double, 2> outward(int side) {
    switch (side) {
        case 0: return {-1, 0};
        case 1: return {1, 0};
        case 2: return {0, -1};
        default: return {0, 1};
    }
}

void make_shape(Rng& r, SynthLayer& L, SynthLayer::Kind kind, double R) {
    L.kind = kind;
    switch (kind) {
        case SynthLayer::Kind::Ellipse:
            L.a = R;
            L.b = R * r.uni(0.6, 0.9);
            break;
        case SynthLayer::Kind::RoundedRect:
            L.a = R * r.uni(0.8, 1.0);
            L.b = R * r.uni(0.6, 0.85);
            L.corner = std::min(L.a, L.b) * r.uni(0.2, 0.5);
            break;
        case SynthLayer::Kind::Polygon: {
            const int n = 5 + r.pick(4);
            for (int j = 0; j < n; ++j) {
                const double ang = 2 * kPi * (j + r.uni(-0.25, 0.25)) / n;
                const double rad = R * r.uni(0.8, 1.1);
                L.vertices.push_back({rad * std::cos(ang), rad * std::sin(ang)});
            }
            break;
        }
        case SynthLayer::Kind::Plane: break;
    }
}

// Scale and rotation of an object: smooth, modest changes over the clip.
void make_pose_curves(Rng& r, SynthLayer& L) {
    auto& m = L.motion;
    const double s0 = r.uni(0.9, 1.1);
    m.scale = fixed(s0);
    m.scale.end[0] = s0 * r.uni(0.85, 1.15);
    m.scale.wobble[0] = r.uni(0.0, 0.04);
    m.scale.freq = r.uni(0.5, 1.5);
    m.scale.phase = r.uni(0, 2 * kPi);
    const double a0 = r.uni(0, 2 * kPi);
    m.angle = fixed(a0);
    m.angle.end[0] = a0 + r.uni(-0.8, 0.8);
    m.angle.wobble[0] = r.uni(0.0, 0.1);
    m.angle.freq = r.uni(0.5, 1.5);
    m.angle.phase = r.uni(0, 2 * kPi);
}

double max_scale(const SynthLayer& L) {
    const auto& s = L.motion.scale;
    return std::max(s.start[0], s.end[0]) + std::abs(s.wobble[0]);
}

void set_centre(Rng& r, SynthLayer& L, std::array<double, 2> from, std::array<double, 2> to, double wobble) {
    auto& c = L.motion.centre;
    c.start = from;
    c.end = to;
    c.wobble = {r.uni(-wobble, wobble), r.uni(-wobble, wobble)};
    c.freq = r.uni(0.5, 1.5);
    c.phase = r.uni(0, 2 * kPi);
}

SynthLayer background(Rng& r, int W, int H, double pan_min, double pan_max) {
    SynthLayer L;
    L.kind = SynthLayer::Kind::Plane;
    L.id = 0;
    L.depth = 10;
    L.role = "background";
    L.texture = make_texture(r, hsv(r.uni(), 0.3, 0.55), 6, 0.3, 7, 40);
    L.motion.scale = fixed(1);
    L.motion.angle = fixed(0);
    const double dir = r.uni(0, 2 * kPi), len = r.uni(pan_min, pan_max) * W;
    if (pan_max > 0)
        set_centre(r, L, {0, 0}, {len * std::cos(dir), len * std::sin(dir)}, 0.01 * std::min(W, H));
    else
        L.motion.centre = fixed(0, 0);
    return L;
}

SynthLayer object(Rng& r, int id, SynthLayer::Kind kind, double R, double hue) {
    SynthLayer L;
    L.id = id;
    make_shape(r, L, kind, R);
    make_pose_curves(r, L);
    L.texture = make_texture(r, hsv(hue, r.uni(0.5, 0.65), r.uni(0.62, 0.72)), 4, 0.22, 6, 26);
    return L;
}

SynthScene draw_layers(Rng& r, const SynthOptions& o) {
    const int W = o.width, H = o.height;
    const double m = std::min(W, H);
    const std::array<double, 2> C = {(W - 1) / 2.0, (H - 1) / 2.0};
    SynthScene s;
    s.layers.push_back(background(r, W, H, 0.06, 0.12));
    std::vector<SynthLayer::Kind> kinds = {SynthLayer::Kind::Ellipse, SynthLayer::Kind::RoundedRect,
                                           SynthLayer::Kind::Polygon};
    r.shuffle(kinds);
    std::vector<std::string> roles = {"enters", "leaves", "stays"};
    r.shuffle(roles);
    std::vector<double> depths = {2.5, 4.0, 5.5};
    r.shuffle(depths);
    const double hue0 = r.uni();
    const int in_side = r.pick(4);
    const int out_side = (in_side + 1 + r.pick(3)) % 4;
    for (int k = 1; k <= 3; ++k) {
        SynthLayer L = object(r, k, kinds[k - 1], m * r.uni(0.14, 0.2), hue0 + (k - 1) / 3.0 + r.uni(-0.05, 0.05));
        L.role = roles[k - 1];
        L.depth = depths[k - 1] + r.uni(-0.4, 0.4);
        const double wob = 0.03 * m;
        const double margin = max_scale(L) * L.bound_radius() + std::sqrt(2.0) * wob + 2;
        if (L.role == "enters") {
            const auto d = outward(in_side);
            const double h = (d[0] != 0 ? W : H) / 2.0;
            const double f = r.uni(0.15, 0.45) * h, lat = r.uni(-0.12, 0.12) * m;
            set_centre(r, L, beyond(r, in_side, margin, W, H),
                       {C[0] + d[0] * f + d[1] * lat, C[1] + d[1] * f + d[0] * lat}, wob);
        } else if (L.role == "leaves") {
            const auto d = outward(out_side);
            const double f = r.uni(0.0, 0.15) * m, lat = r.uni(-0.12, 0.12) * m;
            set_centre(r, L, {C[0] + d[0] * f + d[1] * lat, C[1] + d[1] * f + d[0] * lat},
                       beyond(r, out_side, margin, W, H), wob);
        } else {
            const std::array<double, 2> from = {C[0] + r.uni(-0.12, 0.12) * m, C[1] + r.uni(-0.12, 0.12) * m};
            const double dir = r.uni(0, 2 * kPi), len = r.uni(0.1, 0.25) * m;
            set_centre(r, L, from, {from[0] + len * std::cos(dir), from[1] + len * std::sin(dir)}, wob);
        }
        s.layers.push_back(std::move(L));
    }
    return s;
}

SynthScene draw_pan(Rng& r, const SynthOptions& o) {
    SynthScene s;
    s.layers.push_back(background(r, o.width, o.height, 0.12, 0.25));
    return s;
}

SynthScene draw_cross(Rng& r, const SynthOptions& o) {
    const int W = o.width, H = o.height;
    const double m = std::min(W, H);
    const double cy = (H - 1) / 2.0;
    SynthScene s;
    s.layers.push_back(background(r, W, H, 0, 0));
    std::vector<SynthLayer::Kind> kinds = {SynthLayer::Kind::Ellipse, SynthLayer::Kind::RoundedRect,
                                           SynthLayer::Kind::Polygon};
    r.shuffle(kinds);
    const double hue0 = r.uni();
    const double flip = r.sign();
    const bool first_in_front = r.uni() < 0.5;
    for (int k = 1; k <= 2; ++k) {
        SynthLayer L = object(r, k, kinds[k - 1], m * r.uni(0.15, 0.21), hue0 + (k - 1) * 0.5 + r.uni(-0.08, 0.08));
        L.role = "crosses";
        L.depth = ((k == 1) == first_in_front ? 3.0 : 5.0) + r.uni(-0.4, 0.4);
        const double dir = (k == 1 ? 1 : -1) * flip;
        const double x0 = W / 2.0 - dir * r.uni(0.28, 0.36) * W, x1 = W / 2.0 + dir * r.uni(0.28, 0.36) * W;
        set_centre(r, L, {x0, cy + r.uni(-0.12, 0.12) * m}, {x1, cy + r.uni(-0.12, 0.12) * m}, 0.03 * m);
        s.layers.push_back(std::move(L));
    }
    return s;
}

// Poses of every layer at one instant, and the layers nearest first.
struct Instant {
    std::vector<SynthPose> poses;
    std::vector<size_t> order;  // indices into layers, nearest first
};

std::vector<size_t> depth_order(const SynthScene& s) {
    std::vector<size_t> order(s.layers.size());
    std::iota(order.begin(), order.end(), size_t{0});
    std::stable_sort(order.begin(), order.end(), [&](size_t a, size_t b) { return s.layers[a].depth < s.layers[b].depth; });
    return order;
}

Instant instant(const SynthScene& s, double u) {
    Instant in;
    for (size_t l = 0; l < s.layers.size(); ++l) in.poses.push_back(s.pose(l, u));
    in.order = depth_order(s);
    return in;
}

size_t front_at(const SynthScene& s, const Instant& in, double x, double y) {
    for (size_t l : in.order) {
        const auto p = in.poses[l].to_layer(x, y);
        if (s.layers[l].covers(p[0], p[1])) return l;
    }
    return 0;  // the background plane covers everything; not reached
}

// True when a layer nearer than layer l covers image position (x, y).
bool nearer_covers(const SynthScene& s, const Instant& in, size_t l, double x, double y) {
    for (size_t o : in.order) {
        if (o == l || s.layers[o].depth >= s.layers[l].depth) return false;
        const auto p = in.poses[o].to_layer(x, y);
        if (s.layers[o].covers(p[0], p[1])) return true;
    }
    return false;
}

}  // namespace

std::vector<ExactPriorTracks> synth_exact_prior(const SynthScene& s, int grid) {
    const int W = s.options.width, H = s.options.height, T = s.output_frames();
    if (grid < 1 || grid > 256) throw InputError("--exact-prior must be in 1..256 (pixels between query points)");
    std::vector<Instant> instants;
    for (int i = 0; i < T; ++i) instants.push_back(instant(s, s.u_of(i)));
    const int Q = std::min(T, 50);
    std::vector<ExactPriorTracks> out;
    for (int k = 0; k < Q; ++k) {
        const int q = Q == T ? k : (int)std::lround((double)k * (T - 1) / (Q - 1));
        ExactPriorTracks tr;
        tr.query_frame = q;
        std::vector<std::array<double, 3>> pts;  // layer, layer-space x, y
        for (int y = grid / 2; y < H; y += grid)
            for (int x = grid / 2; x < W; x += grid) {
                const size_t l = front_at(s, instants[q], x, y);
                const auto p = instants[q].poses[l].to_layer(x, y);
                pts.push_back({(double)l, p[0], p[1]});
            }
        tr.points = (int)pts.size();
        for (const auto& p : pts) tr.layer.push_back((int)p[0]);
        tr.rows.resize((size_t)T * tr.points * 4);
        for (int t = 0; t < T; ++t)
            for (int n = 0; n < tr.points; ++n) {
                const size_t l = (size_t)pts[n][0];
                const auto x = instants[t].poses[l].to_image(pts[n][1], pts[n][2]);
                const bool inside = x[0] >= -0.5 && x[0] < W - 0.5 && x[1] >= -0.5 && x[1] < H - 0.5;
                const bool occluded = !inside || nearer_covers(s, instants[t], l, x[0], x[1]);
                float* r = &tr.rows[((size_t)t * tr.points + n) * 4];
                r[0] = (float)x[0], r[1] = (float)x[1], r[2] = occluded ? 10.f : -10.f, r[3] = occluded ? 10.f : -10.f;
            }
        out.push_back(std::move(tr));
    }
    return out;
}

namespace {

// Visible pixel-centre counts of every layer at the check times: [kCheckTimes][layers].
std::vector<std::vector<int>> visible_counts(const SynthScene& s) {
    const int W = s.options.width, H = s.options.height;
    std::vector<std::vector<int>> c(kCheckTimes, std::vector<int>(s.layers.size(), 0));
    for (int j = 0; j < kCheckTimes; ++j) {
        const Instant in = instant(s, (double)j / (kCheckTimes - 1));
        for (int y = 0; y < H; ++y)
            for (int x = 0; x < W; ++x) ++c[j][front_at(s, in, x, y)];
    }
    return c;
}

// The scene checks every seed must pass: each object at least 40% visible at some time, the entering one
// invisible at the start, the leaving one at the end, and (with two objects or more) objects overlapping
// in the image at some time.
bool valid(const SynthScene& s) {
    if (s.layers.size() < 2) return true;
    const int W = s.options.width, H = s.options.height;
    const auto counts = visible_counts(s);
    for (size_t l = 1; l < s.layers.size(); ++l) {
        int best = 0;
        for (const auto& c : counts) best = std::max(best, c[l]);
        const auto& sc = s.layers[l].motion.scale;
        const double smin = std::min(sc.start[0], sc.end[0]) - std::abs(sc.wobble[0]);
        if (best < 0.4 * s.layers[l].area() * smin * smin) return false;
        if (s.layers[l].role == "enters" && counts.front()[l] != 0) return false;
        if (s.layers[l].role == "leaves" && counts.back()[l] != 0) return false;
    }
    int overlap = 0;
    for (int j = 0; j < kCheckTimes; ++j) {
        const Instant in = instant(s, (double)j / (kCheckTimes - 1));
        for (int y = 0; y < H; y += 2)
            for (int x = 0; x < W; x += 2) {
                int n = 0;
                for (size_t l = 1; l < s.layers.size(); ++l) {
                    const auto p = in.poses[l].to_layer(x, y);
                    n += s.layers[l].covers(p[0], p[1]) ? 1 : 0;
                }
                overlap += n >= 2 ? 1 : 0;
            }
    }
    return overlap >= 10;
}

nlohmann::json curve_json(const SynthCurve& c, bool scalar) {
    nlohmann::json j;
    if (scalar) {
        j["start"] = c.start[0];
        j["end"] = c.end[0];
        j["wobble"] = c.wobble[0];
    } else {
        j["start"] = c.start;
        j["end"] = c.end;
        j["wobble"] = c.wobble;
    }
    j["freq"] = c.freq;
    j["phase"] = c.phase;
    return j;
}

nlohmann::json layer_json(const SynthLayer& L, int tracks) {
    nlohmann::json j;
    j["id"] = L.id;
    j["kind"] = L.kind_name();
    j["role"] = L.role;
    j["depth"] = L.depth;
    nlohmann::json shape = nlohmann::json::object();
    if (L.kind == SynthLayer::Kind::Ellipse) shape["half_extents"] = {L.a, L.b};
    if (L.kind == SynthLayer::Kind::RoundedRect) {
        shape["half_extents"] = {L.a, L.b};
        shape["corner_radius"] = L.corner;
    }
    if (L.kind == SynthLayer::Kind::Polygon) shape["vertices"] = L.vertices;
    if (L.kind != SynthLayer::Kind::Plane) shape["area"] = L.area();
    j["shape"] = shape;
    j["motion"] = {{"centre", curve_json(L.motion.centre, false)},
                   {"angle", curve_json(L.motion.angle, true)},
                   {"scale", curve_json(L.motion.scale, true)}};
    nlohmann::json waves = nlohmann::json::array();
    for (const auto& w : L.texture.waves) waves.push_back({{"k", w.k}, {"phase", w.phase}, {"colour", w.colour}});
    j["texture"] = {{"base", L.texture.base}, {"waves", waves}};
    j["tracks"] = tracks;
    return j;
}


}  // namespace

const std::vector<std::string>& synth_scene_names() {
    static const std::vector<std::string> names = {"layers", "pan", "cross"};
    return names;
}

std::array<double, 2> SynthCurve::at(double u) const {
    const double w = std::sin(2 * kPi * freq * u + phase);
    return {start[0] + (end[0] - start[0]) * u + wobble[0] * w, start[1] + (end[1] - start[1]) * u + wobble[1] * w};
}

std::array<double, 3> SynthTexture::at(double x, double y) const {
    std::array<double, 3> c = base;
    for (const auto& w : waves) {
        const double v = std::sin(w.k[0] * x + w.k[1] * y + w.phase);
        for (int i = 0; i < 3; ++i) c[i] += w.colour[i] * v;
    }
    for (auto& v : c) v = std::clamp(v, 0.0, 1.0);
    return c;
}

const char* SynthLayer::kind_name() const {
    switch (kind) {
        case Kind::Plane: return "plane";
        case Kind::Ellipse: return "ellipse";
        case Kind::RoundedRect: return "rounded_rect";
        case Kind::Polygon: return "polygon";
    }
    return "?";
}

bool SynthLayer::covers(double x, double y) const {
    switch (kind) {
        case Kind::Plane: return true;
        case Kind::Ellipse: return (x / a) * (x / a) + (y / b) * (y / b) <= 1.0;
        case Kind::RoundedRect: {
            const double qx = std::abs(x) - (a - corner), qy = std::abs(y) - (b - corner);
            const double ox = std::max(qx, 0.0), oy = std::max(qy, 0.0);
            return std::sqrt(ox * ox + oy * oy) + std::min(std::max(qx, qy), 0.0) <= corner;
        }
        case Kind::Polygon: {
            bool in = false;
            const size_t n = vertices.size();
            for (size_t i = 0, j = n - 1; i < n; j = i++) {
                const auto& p = vertices[i];
                const auto& q = vertices[j];
                if ((p[1] > y) != (q[1] > y) && x < (q[0] - p[0]) * (y - p[1]) / (q[1] - p[1]) + p[0]) in = !in;
            }
            return in;
        }
    }
    return false;
}

double SynthLayer::bound_radius() const {
    switch (kind) {
        case Kind::Plane: return 0;
        case Kind::Ellipse: return std::max(a, b);
        case Kind::RoundedRect: return std::hypot(a, b);
        case Kind::Polygon: {
            double r = 0;
            for (const auto& v : vertices) r = std::max(r, std::hypot(v[0], v[1]));
            return r;
        }
    }
    return 0;
}

double SynthLayer::area() const {
    switch (kind) {
        case Kind::Plane: return 0;
        case Kind::Ellipse: return kPi * a * b;
        case Kind::RoundedRect: return 4 * a * b - (4 - kPi) * corner * corner;
        case Kind::Polygon: {
            double s = 0;
            const size_t n = vertices.size();
            for (size_t i = 0, j = n - 1; i < n; j = i++) s += vertices[j][0] * vertices[i][1] - vertices[i][0] * vertices[j][1];
            return std::abs(s) / 2;
        }
    }
    return 0;
}

std::array<double, 2> SynthPose::to_image(double px, double py) const {
    return {cx + s * (cos_t * px - sin_t * py), cy + s * (sin_t * px + cos_t * py)};
}

std::array<double, 2> SynthPose::to_layer(double x, double y) const {
    const double dx = x - cx, dy = y - cy;
    return {(cos_t * dx + sin_t * dy) / s, (-sin_t * dx + cos_t * dy) / s};
}

double SynthScene::u_of(int i) const { return ((double)i / options.substeps) / (options.frames - 1); }

SynthPose SynthScene::pose(size_t layer, double u) const {
    const auto& m = layers[layer].motion;
    SynthPose p;
    const auto c = m.centre.at(u);
    p.cx = c[0];
    p.cy = c[1];
    const double th = m.angle.at(u)[0];
    p.cos_t = std::cos(th);
    p.sin_t = std::sin(th);
    p.s = m.scale.at(u)[0];
    return p;
}

size_t SynthScene::front(double x, double y, double u) const { return front_at(*this, instant(*this, u), x, y); }

SynthScene make_synth_scene(const SynthOptions& o) {
    const auto& names = synth_scene_names();
    if (std::find(names.begin(), names.end(), o.name) == names.end()) {
        std::string list;
        for (const auto& n : names) list += (list.empty() ? "" : ", ") + n;
        throw InputError("unknown synthetic scene '" + o.name + "' (scenes: " + list + ")");
    }
    if (o.width < 16 || o.height < 16 || o.width > 4096 || o.height > 4096)
        throw InputError("--size " + std::to_string(o.width) + "x" + std::to_string(o.height) +
                         ": width and height must be in 16..4096");
    if (o.frames < 2 || o.frames > 10000) throw InputError("--frames must be in 2..10000");
    if (o.substeps < 1 || o.substeps > 64) throw InputError("--substeps must be in 1..64");
    if ((int64_t)(o.frames - 1) * o.substeps + 1 > 10000)
        throw InputError("--frames and --substeps give more than 10000 frames");
    // One stream per (scene name, seed); redraw deterministically until the checks pass.
    uint64_t h = 1469598103934665603ull;
    for (char c : o.name) h = (h ^ (unsigned char)c) * 1099511628211ull;
    Rng r(o.seed ^ h);
    SynthScene s;
    for (int attempt = 1; attempt <= 200; ++attempt) {
        s = o.name == "pan" ? draw_pan(r, o) : o.name == "cross" ? draw_cross(r, o) : draw_layers(r, o);
        s.options = o;
        s.attempts = attempt;
        if (valid(s)) break;
    }
    return s;
}

SynthFrame render_synth_frame(const SynthScene& s, int i) {
    const int W = s.options.width, H = s.options.height;
    const Instant in = instant(s, s.u_of(i));
    SynthFrame f;
    f.width = W;
    f.height = H;
    f.rgb.resize((size_t)W * H * 3);
    f.mask.resize((size_t)W * H);
    f.depth.resize((size_t)W * H);
    for (int y = 0; y < H; ++y)
        for (int x = 0; x < W; ++x) {
            double acc[3] = {0, 0, 0};
            for (int sy = 0; sy < kSamples; ++sy)
                for (int sx = 0; sx < kSamples; ++sx) {
                    const double px = x - 0.5 + (sx + 0.5) / kSamples, py = y - 0.5 + (sy + 0.5) / kSamples;
                    const size_t l = front_at(s, in, px, py);
                    const auto p = in.poses[l].to_layer(px, py);
                    const auto c = s.layers[l].texture.at(p[0], p[1]);
                    for (int k = 0; k < 3; ++k) acc[k] += c[k];
                }
            const size_t idx = (size_t)y * W + x;
            for (int k = 0; k < 3; ++k)
                f.rgb[idx * 3 + k] = (uint8_t)std::lround(255.0 * std::clamp(acc[k] / (kSamples * kSamples), 0.0, 1.0));
            const size_t l = front_at(s, in, x, y);
            f.mask[idx] = (uint8_t)s.layers[l].id;
            f.depth[idx] = (float)s.layers[l].depth;
        }
    return f;
}

TrackSet synth_tracks(const SynthScene& s, std::vector<int>* layer_of) {
    const int W = s.options.width, H = s.options.height, T = s.output_frames();
    std::vector<Instant> instants;
    for (int i = 0; i < T; ++i) instants.push_back(instant(s, s.u_of(i)));

    // Points per layer in proportion to the mean visible area at the check times.
    const auto counts = visible_counts(s);
    std::vector<double> area(s.layers.size(), 0.0);
    for (const auto& c : counts)
        for (size_t l = 0; l < c.size(); ++l) area[l] += (double)c[l] / kCheckTimes;
    const double total = std::accumulate(area.begin(), area.end(), 0.0);

    Rng r(s.options.seed * 7919 + 17);
    struct Track {
        int layer;
        std::vector<float> xy;
        std::vector<uint8_t> occ;
    };
    std::vector<Track> tracks;
    auto follow = [&](size_t l, double px, double py, Track& t) {
        t.layer = (int)l;
        t.xy.resize((size_t)T * 2);
        t.occ.resize(T);
        bool any = false;
        for (int i = 0; i < T; ++i) {
            const auto x = instants[i].poses[l].to_image(px, py);
            t.xy[2 * i] = (float)x[0];
            t.xy[2 * i + 1] = (float)x[1];
            const bool inside = x[0] >= -0.5 && x[0] < W - 0.5 && x[1] >= -0.5 && x[1] < H - 0.5;
            t.occ[i] = (!inside || nearer_covers(s, instants[i], l, x[0], x[1])) ? 1 : 0;
            any |= t.occ[i] == 0;
        }
        return any;
    };
    // Objects get their share (at least kMinObjectTracks), the background the rest (at least its share of
    // what is left over).
    std::vector<int> targets(s.layers.size(), 0);
    int object_total = 0;
    for (size_t l = 1; l < s.layers.size(); ++l) {
        targets[l] = std::max(kMinObjectTracks, (int)std::lround(kTargetTracks * area[l] / std::max(total, 1.0)));
        object_total += targets[l];
    }
    targets[0] = std::max(kMinObjectTracks, kTargetTracks - object_total);
    for (size_t l = 0; l < s.layers.size(); ++l) {
        const SynthLayer& L = s.layers[l];
        const int target = targets[l];
        if (area[l] <= 0 && l == 0) continue;
        // Region of layer space to sample: the shape's bounding square, or for the plane every point the
        // image shows at some written frame.
        double x0, x1, y0, y1, region_area;
        if (L.kind == SynthLayer::Kind::Plane) {
            x0 = y0 = 1e300;
            x1 = y1 = -1e300;
            for (int i = 0; i < T; ++i)
                for (double cx : {-0.5, W - 0.5})
                    for (double cy : {-0.5, H - 0.5}) {
                        const auto p = instants[i].poses[l].to_layer(cx, cy);
                        x0 = std::min(x0, p[0]);
                        x1 = std::max(x1, p[0]);
                        y0 = std::min(y0, p[1]);
                        y1 = std::max(y1, p[1]);
                    }
            region_area = std::max(area[l], 1.0);
        } else {
            x0 = y0 = -L.bound_radius();
            x1 = y1 = L.bound_radius();
            region_area = L.area();
        }
        // A jittered grid; the cell is refined until the count of ever-visible points is near the target.
        double cell = std::sqrt(region_area / target);
        std::vector<Track> best;
        for (int iter = 0; iter < 12; ++iter) {
            std::vector<Track> got;
            Rng jr(r.next());
            const int nx = std::max(1, (int)std::ceil((x1 - x0) / cell)), ny = std::max(1, (int)std::ceil((y1 - y0) / cell));
            for (int gy = 0; gy < ny; ++gy)
                for (int gx = 0; gx < nx; ++gx) {
                    const double px = x0 + (gx + jr.uni(0.1, 0.9)) * cell, py = y0 + (gy + jr.uni(0.1, 0.9)) * cell;
                    if (!L.covers(px, py)) continue;
                    Track t;
                    if (follow(l, px, py, t)) got.push_back(std::move(t));
                }
            best = std::move(got);
            const int n = (int)best.size();
            const bool enough = l == 0 || n >= kMinObjectTracks;
            if (enough && n >= 0.9 * target && n <= 1.1 * target) break;
            if (n == 0) {
                cell *= 0.5;
            } else {
                cell *= std::clamp(std::sqrt((double)n / target), 0.5, 2.0);
                if (!enough) cell *= 0.95;
            }
            cell = std::max(cell, 0.05);
        }
        for (auto& t : best) tracks.push_back(std::move(t));
    }

    TrackSet ts;
    ts.frames = T;
    ts.width = W;
    ts.height = H;
    if (layer_of) layer_of->clear();
    for (const auto& t : tracks) {
        int q = 0;
        while (t.occ[q]) ++q;
        ts.queries.insert(ts.queries.end(), {(float)q, t.xy[2 * q], t.xy[2 * q + 1]});
        ts.xy.insert(ts.xy.end(), t.xy.begin(), t.xy.end());
        ts.occluded.insert(ts.occluded.end(), t.occ.begin(), t.occ.end());
        if (layer_of) layer_of->push_back(t.layer);
    }
    return ts;
}

void write_synth(const SynthOptions& o, const std::string& output) {
    const SynthScene s = make_synth_scene(o);  // checks the options first
    if (o.exact_prior < 0 || o.exact_prior > 256) throw InputError("--exact-prior must be in 1..256 (pixels between query points)");
    if (output.empty()) throw InputError("synth needs an output folder (-o DIR)");
    const fs::path out = fs::absolute(output);
    std::error_code ec;
    const bool replace = io::check_output_folder(out, o.force, {"synth.json"}, "output folder", "a synth folder");
    io::StagedFolder staged(out);
    const fs::path& tmp = staged.path();
    for (const char* sub : {"images", "masks", "marigold/depth_npy"}) {
        fs::create_directories(tmp / sub, ec);
        if (ec) throw InputError("cannot create " + (tmp / sub).string() + ": " + ec.message());
    }
    const int W = o.width, H = o.height, T = s.output_frames();
    for (int i = 0; i < T; ++i) {
        const SynthFrame f = render_synth_frame(s, i);
        io::write_png_u8((tmp / "images" / io::frame_file_name(i, ".png")).string(), W, H, 3, f.rgb.data());
        io::write_png_u8((tmp / "masks" / io::frame_file_name(i, ".png")).string(), W, H, 1, f.mask.data());
        io::write_npy((tmp / "marigold" / "depth_npy" / io::frame_file_name(i, ".npy")).string(), {(size_t)H, (size_t)W},
                      f.depth.data());
    }
    std::vector<int> layer_of;
    const TrackSet tracks = synth_tracks(s, &layer_of);
    write_tracks_npz((tmp / "gt_tracks.npz").string(), tracks);

    nlohmann::json j;
    j["format"] = "vgr-synth";
    j["version"] = 1;
    j["name"] = o.name;
    j["seed"] = o.seed;
    j["width"] = W;
    j["height"] = H;
    j["frames"] = T;
    j["fps"] = s.fps * o.substeps;
    j["substeps"] = o.substeps;
    j["clip_frames"] = o.frames;
    j["clip_fps"] = s.fps;
    j["time"] = "u = (i / substeps) / (clip_frames - 1) for written frame i";
    j["attempts"] = s.attempts;
    nlohmann::json layers = nlohmann::json::array();
    for (size_t l = 0; l < s.layers.size(); ++l)
        layers.push_back(layer_json(s.layers[l], (int)std::count(layer_of.begin(), layer_of.end(), (int)l)));
    j["layers"] = layers;
    j["tracks"] = tracks.size();
    if (o.exact_prior > 0) {
        fs::create_directories(tmp / "bootstapir", ec);
        for (const auto& tr : synth_exact_prior(s, o.exact_prior))
            for (int t = 0; t < T; ++t)
                io::write_npy((tmp / "bootstapir" / (std::to_string(tr.query_frame) + "_" + std::to_string(t) + ".npy")).string(),
                              {(size_t)tr.points, 4}, &tr.rows[(size_t)t * tr.points * 4]);
        j["exact_prior_grid"] = o.exact_prior;
    }
    io::write_file_atomic((tmp / "synth.json").string(), j.dump(2) + "\n");
    staged.commit("clip", replace);
}

}  // namespace vgr::eval
