// Owns: the implementation of model_render.hpp — views, camera paths, the scene's depth statistics and the
// device render of a model at any time.
#include "serve/model_render.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <fstream>
#include <sstream>

#include "host/errors.hpp"

namespace vgr::serve {

namespace {

constexpr double kPi = 3.14159265358979323846;

// Parses exactly `n` comma-separated finite numbers; false otherwise.
bool parse_numbers(const std::string& text, size_t n, std::vector<double>& out) {
    out.clear();
    std::stringstream ss(text);
    std::string part;
    while (std::getline(ss, part, ',')) {
        const size_t a = part.find_first_not_of(" \t\r"), b = part.find_last_not_of(" \t\r");
        if (a == std::string::npos) return false;
        part = part.substr(a, b - a + 1);
        char* end = nullptr;
        const double v = std::strtod(part.c_str(), &end);
        if (end != part.c_str() + part.size() || !std::isfinite(v)) return false;
        out.push_back(v);
    }
    return out.size() == n && (text.empty() || text.back() != ',');
}

View view_of(const std::vector<double>& v) { return View{v[0], v[1], v[2], v[3], v[4], v[5]}; }

// Row-major product of 3x3 matrices.
std::array<double, 9> mul(const std::array<double, 9>& a, const std::array<double, 9>& b) {
    std::array<double, 9> r{};
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j)
            for (int k = 0; k < 3; ++k) r[i * 3 + j] += a[i * 3 + k] * b[k * 3 + j];
    return r;
}

}  // namespace

// The largest camera translation taken (model units; the image spans -1..1 in x and y).
constexpr double kMaxViewShift = 1000;

View parse_view(const std::string& text, const std::string& option) {
    std::vector<double> v;
    if (!parse_numbers(text, 6, v))
        throw InputError(option + " '" + text + "' is not six numbers yaw,pitch,roll,tx,ty,tz (degrees, model units)");
    for (int k = 0; k < 3; ++k)
        if (std::abs(v[k]) > 360) throw InputError(option + " '" + text + "': rotations must lie within +-360 degrees");
    for (int k = 3; k < 6; ++k)
        if (std::abs(v[k]) > kMaxViewShift)
            throw InputError(option + " '" + text + "': translations must lie within +-1000 model units (the image spans -1..1)");
    return view_of(v);
}

View ViewPath::at(double t) const {
    if (times.empty()) return {};
    if (t <= times.front()) return views.front();
    if (t >= times.back()) return views.back();
    const size_t k = (size_t)(std::upper_bound(times.begin(), times.end(), t) - times.begin());
    const double a = (t - times[k - 1]) / (times[k] - times[k - 1]);
    const View &p = views[k - 1], &q = views[k];
    auto mix = [a](double x, double y) { return x + a * (y - x); };
    return View{mix(p.yaw, q.yaw), mix(p.pitch, q.pitch), mix(p.roll, q.roll), mix(p.tx, q.tx), mix(p.ty, q.ty), mix(p.tz, q.tz)};
}

ViewPath read_view_path(const std::string& path) {
    std::ifstream in(path);
    if (!in) throw InputError("--view-path " + path + ": cannot read the file");
    std::string line;
    int lineno = 0;
    ViewPath p;
    bool header = false;
    while (std::getline(in, line)) {
        ++lineno;
        if (!line.empty() && line.back() == '\r') line.pop_back();
        if (line.find_first_not_of(" \t") == std::string::npos || line[0] == '#') continue;
        std::string compact;
        for (char ch : line)
            if (ch != ' ' && ch != '\t') compact += ch;
        if (!header) {
            if (compact != "t,yaw,pitch,roll,tx,ty,tz")
                throw InputError(path + ":" + std::to_string(lineno) + ": expected the header t,yaw,pitch,roll,tx,ty,tz");
            header = true;
            continue;
        }
        std::vector<double> v;
        if (!parse_numbers(compact, 7, v))
            throw InputError(path + ":" + std::to_string(lineno) + ": expected seven numbers t,yaw,pitch,roll,tx,ty,tz");
        bool in_range = std::abs(v[0]) <= 1e9;
        for (int k = 1; k < 7; ++k) in_range = in_range && std::abs(v[k]) <= (k <= 3 ? 360 : kMaxViewShift);
        if (!in_range)
            throw InputError(path + ":" + std::to_string(lineno) +
                             ": rotations must lie within +-360 degrees and translations within +-1000 model units");
        if (!p.times.empty() && v[0] <= p.times.back())
            throw InputError(path + ":" + std::to_string(lineno) + ": times must increase");
        p.times.push_back(v[0]);
        p.views.push_back(view_of({v[1], v[2], v[3], v[4], v[5], v[6]}));
    }
    if (p.times.empty()) throw InputError(path + ": the camera path holds no view");
    return p;
}

double scene_centre_depth(const HostModel& m) {
    const auto z = sampled_depths(m);
    return z.empty() ? 1.0 : z[z.size() / 2];
}

void depth_range(const HostModel& m, double p, double& near, double& far) {
    const auto z = sampled_depths(m);
    if (z.empty()) {
        near = 0, far = 1;
        return;
    }
    near = z[(size_t)(p * (z.size() - 1))];
    far = z[(size_t)((1 - p) * (z.size() - 1))];
    if (!(far > near)) far = near + 1e-3;
}

SplatCamera view_camera(const ModelConfig& c, const View& v, double centre_z) {
    const double y = v.yaw * kPi / 180, p = v.pitch * kPi / 180, r = v.roll * kPi / 180;
    const std::array<double, 9> Ry = {std::cos(y), 0, std::sin(y), 0, 1, 0, -std::sin(y), 0, std::cos(y)};
    const std::array<double, 9> Rx = {1, 0, 0, 0, std::cos(p), -std::sin(p), 0, std::sin(p), std::cos(p)};
    const std::array<double, 9> Rz = {std::cos(r), -std::sin(r), 0, std::sin(r), std::cos(r), 0, 0, 0, 1};
    const auto R = mul(Rz, mul(Rx, Ry));
    SplatCamera cam;
    for (int k = 0; k < 9; ++k) cam.Rv[k] = (float)R[k];
    const double t[3] = {v.tx, v.ty, v.tz};
    for (int i = 0; i < 3; ++i) cam.tv[i] = (float)(t[i] + (i == 2 ? centre_z : 0) - R[i * 3 + 2] * centre_z);
    cam.bg = {c.background[0], c.background[1], c.background[2]};
    cam.bg_depth = c.background_depth;
    return cam;
}

namespace {

SplatConfig engine_config(const ModelConfig& c, Channels ch, int W, int H) {
    SplatConfig sc;
    sc.width = W;
    sc.height = H;
    use_basis(sc, c);
    sc.C = ch == Channels::Attributes ? c.attributes() : ch == Channels::Flow ? 2 : 0;
    return sc;
}

}  // namespace

ModelRenderer::ModelRenderer(Runtime& rt, const HostModel& m, Channels channels, int width, int height)
    : rt_(rt),
      m_(m),
      ch_(channels),
      W_(width > 0 ? width : m.config.width),
      H_(height > 0 ? height : m.config.height),
      g_(upload_model(rt, m, std::max<size_t>(m.count, 1))),
      engine_(rt, engine_config(m.config, channels, W_, H_)) {
    if (m.count == 0) throw InputError("the model holds no Gaussian to render");
    if (channels == Channels::Attributes && m.config.attributes() == 0)
        throw InputError("the model has no label or feature channels");
    none_ = rt.alloc<float>(1, "render.no_extras");
    if (channels == Channels::Flow) {
        flow_extras_ = rt.alloc<float>(2 * m.count, "render.flow_extras");
        basis1_ = rt.alloc<float>(m.config.nb(), "render.basis1");
        basis2_ = rt.alloc<float>(m.config.nb(), "render.basis2");
        k_disp_ = rt.kernel("serve/flow.cl", "displacement_extras",
                            "-DTRAJ_P=" + std::to_string(m.config.P) + " -DTRAJ_L=" + std::to_string(m.config.L));
    }
}

void ModelRenderer::render(double t, const SplatCamera& cam, RenderMaps& out, double flow_from, double flow_to) {
    const ModelConfig& c = m_.config;
    const GaussianBuffers* in = &g_;
    GaussianBuffers view;
    if (ch_ == Channels::None) {
        view = g_.view(none_, m_.count);
        in = &view;
    } else if (ch_ == Channels::Flow) {
        auto to_float = [](const std::vector<double>& b) { return std::vector<float>(b.begin(), b.end()); };
        rt_.write(basis1_, to_float(trajectory_basis(c.P, c.L, c.tau(flow_from))));
        rt_.write(basis2_, to_float(trajectory_basis(c.P, c.L, c.tau(flow_to))));
        cl_float16 v{};
        for (int k = 0; k < 9; ++k) v.s[k] = cam.Rv[k];
        const uint32_t n = (uint32_t)m_.count;
        k_disp_.args(n, W_, H_, v, g_.pos_coefs, basis1_, basis2_, flow_extras_);
        const size_t wg = std::min<size_t>(64, rt_.device().max_work_group_size);
        rt_.launch(k_disp_, Range((m_.count + wg - 1) / wg * wg), Range(wg));
        view = g_.view(flow_extras_, m_.count);
        in = &view;
    }
    engine_.forward(*in, cam, (float)c.tau(t));
    out.width = W_;
    out.height = H_;
    out.channels = engine_.config().C;
    out.color = rt_.read(engine_.color());
    out.depth = rt_.read(engine_.depth());
    out.alpha = rt_.read(engine_.alpha());
    out.extras = out.channels > 0 ? rt_.read(engine_.extras()) : std::vector<float>();
    if (ch_ == Channels::Flow) {
        const size_t hw = (size_t)W_ * H_;
        for (size_t p = 0; p < hw; ++p) {
            const float a = out.alpha[p];
            for (int k = 0; k < 2; ++k) out.extras[k * hw + p] = a > 0.05f ? out.extras[k * hw + p] / a : 0.f;
        }
    }
}

}  // namespace vgr::serve
