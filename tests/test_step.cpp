// Owns: the test of one whole training step — FitState's gradient of the weighted total loss against central
// finite differences of that loss, through the real step code (FitState::gradient / FitState::loss, which
// step() calls), with every term on and with each term alone, on every device.
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <map>
#include <cstdlib>
#include <random>

#include "model/model.hpp"
#include "scratch_dir.hpp"
#include "test_devices.hpp"
#include "train/fit_state.hpp"
#include "train/trainer.hpp"
#include "train_scene.hpp"

using namespace vgr;
using namespace vgr::test;
namespace fs = std::filesystem;

namespace {

// Directions in parameter space, one vector per group (empty: 0).
using Direction = std::map<Group, std::vector<double>>;

// Which parameters a term's gradient is complete for (the method's stop-gradients, docs/training.md):
// All — every group (render, depth, ARAP: the rotation is the optimum, so freezing it loses nothing);
// Motion — the motion after t1 only: pos_coefs, and means moved against them so that every position at t1
//   (and so the render at t1) stays put. The flow term blends the position channels with the render's
//   weights and divides by alpha, both detached (kernels/splat/rasterize_bwd.cl, loss/flow.cl), and the
//   Gaussian motion term holds its interpolated target fixed (loss/gauss_flow.cl): their gradients are
//   complete only where the render at t1 does not move;
// Attributes — the label / feature values;
// Opacity — the opacity logits alone (the labels are blended with attached weights, TrainConfig::labels_attached:
//   the label term's gradient is complete along them; opacity moves no pixel, so no rasterizer jump);
// Colors — the colours alone (the render term: its geometric derivatives are swamped, at any step size
//   tried, by the rasterizer's jumps — the 1/255 alpha cut, the 3-sigma extents — and the L1 kinks);
// Total — Motion + Colors + Attributes together, for the sum of every term.
enum class Dirs { All, Depth, Motion, Attributes, Opacity, Colors, Total };

struct Setup {
    const char* name;
    Dirs dirs;
    double h;  // step along the direction (entries of the direction are at most 1e-4)
    void (*weights)(TrainConfig&);
    double tol = 0.02;  // the median of the four directions' relative errors; each within 2.5 tol
};

void only(TrainConfig& c, float render, float depth, float flow, float gflow, float arap, float label, float smooth = 0,
          float gmask = 0) {
    c.w_render = render, c.w_depth = depth, c.w_flow = flow, c.w_gflow = gflow, c.w_arap = arap, c.w_label = label;
    c.w_smooth = smooth, c.w_gmask = gmask;
}

TrainConfig step_config() {
    TrainConfig c;
    c.P = 2, c.L = 2;
    c.init_gaussians = 400, c.max_gaussians = 2000, c.init_opacity = 0.5f;
    c.arap_nodes = 64;
    c.iters = 100;
    return c;
}

// g . v, and the sum over groups of |g_group . v_group| (the scale errors are measured against: random
// directions can make g . v itself cancel to almost nothing).
std::pair<double, double> dot(const Direction& v, const std::map<Group, std::vector<float>>& g) {
    double s = 0, scale = 0;
    for (const auto& [grp, d] : v) {
        double sg = 0;
        for (size_t i = 0; i < d.size(); ++i) sg += d[i] * g.at(grp)[i];
        s += sg;
        scale += std::abs(sg);
    }
    return {s, scale};
}

}  // namespace

TEST_CASE("step: the gradient of a whole training step matches finite differences of its weighted loss") {
    auto d = test::scratch_dir("step-fd");
    const fs::path scene_dir = make_scene(d, 6, 48, 32);
    const Scene s = load_scene(scene_dir.string());
    REQUIRE(s.has_tracks());
    REQUIRE(s.has_depth());
    REQUIRE(s.objects == 1);
    const int t1 = 2, t2 = 4;

    for_each_device([&](Runtime& rt) {
        // A model some steps into a fit (every term on), so that nothing sits at its initial value.
        const TrainConfig base_cfg = step_config();
        HostModel start;
        {
            FitState warm(rt, s, base_cfg, initialise_model(rt, s, base_cfg));
            std::mt19937 rng(7);
            std::vector<int> order;
            for (int it = 0; it < 30; ++it) warm.step(it, rng, order);
            start = download_model(rt, warm.params(), warm.model_config());
        }
        {  // Lifted depths tie (the depth prior is piecewise constant) and Adam moves tied values alike: with
           // equal depths an arbitrarily small step reorders the blending, a jump no gradient sees.  Break them
           // (with init_depth_hold on, hundreds of background Gaussians keep one lifted depth: 0.2 is needed then).
            std::mt19937 jr(5);
            for (size_t i = 0; i < start.count; ++i) start.means[3 * i + 2] += (float)(0.04 * (jr() / 4294967296.0 - 0.5));
        }
        {  // Labels start at 0 and take hundreds of steps to pass 0.5: label a third of the Gaussians (most off
           // the disc's mask), so that the mask term has Gaussians to pull.
            const int A = start.config.attributes();
            for (size_t i = 0; i < start.count; i += 3) start.attributes[i * A] = 0.9f;
        }
        const size_t n = start.count;
        const auto groups = param_groups(start.config);
        const auto b1 = trajectory_basis(start.config.P, start.config.L, start.config.tau(t1));
        const int NB = start.config.nb();

        const Setup setups[] = {
            {"every term", Dirs::Total, 1.0, [](TrainConfig&) {}},
            {"render", Dirs::Colors, 3.0, [](TrainConfig& c) { only(c, 5, 0, 0, 0, 0, 0); }},
            // The depth map is blended with opacity detached (SplatConfig::depth_detached): its gradient is
            // complete along the depths (z of the means and of the trajectory coefficients) only.
            // Its median-and-mean-deviation normalisation has kinks where many pixels sit at the median depth
            // (regions of one lifted depth): measured on models warmed up 29 to 40 steps, on both devices and
            // both rasterizers, the directions are 0.1% to 5.7% off, by the same amount at steps h from 0.005
            // to 0.1 (not a finite-difference error), and at 3-4% on some models in every direction.
            {"depth", Dirs::Depth, 0.05, [](TrainConfig& c) { only(c, 0, 1, 0, 0, 0, 0); }, 0.06},
            {"ARAP", Dirs::All, 0.3, [](TrainConfig& c) { only(c, 0, 0, 0, 0, 0.1f, 0); }},
            {"flow", Dirs::Motion, 0.3, [](TrainConfig& c) { only(c, 0, 0, 2, 0, 0, 0); }},
            {"Gaussian motion", Dirs::Motion, 0.1, [](TrainConfig& c) { only(c, 0, 0, 0, 2, 0, 0); }},
            // The mask term at t2 (its labels detached: piecewise constant in them).
            {"Gaussian mask", Dirs::Motion, 0.3, [](TrainConfig& c) { only(c, 0, 0, 0, 0, 0, 0, 0, 2); }},
            // The label setups: every pixel weighed alike (label_balance 0), then balanced.
            {"labels", Dirs::Attributes, 1.0, [](TrainConfig& c) { only(c, 0, 0, 0, 0, 0, 1); c.label_balance = 0.f; }},
            // Attached: the label term also reaches the weights (with the labels detached this is off by 100%).
            // A negligible flow weight keeps the flow's two position channels ahead of the labels, so that the
            // attached range must be the labels' (extras.cl), not the first channels.
            {"labels through opacity", Dirs::Opacity, 1.0,
             [](TrainConfig& c) { only(c, 0, 0, 1e-6f, 0, 0, 1); c.label_balance = 0.f; }},
            // The disc's pixels weighed as much in total as the rest (TrainConfig::label_balance), along the
            // labels and along opacity (attached).
            {"balanced labels", Dirs::Attributes, 1.0, [](TrainConfig& c) { only(c, 0, 0, 0, 0, 0, 1); c.label_balance = 1.f; }},
            {"balanced labels through opacity", Dirs::Opacity, 1.0,
             [](TrainConfig& c) { only(c, 0, 0, 1e-6f, 0, 0, 1); c.label_balance = 1.f; }},
            {"smooth trajectories", Dirs::Motion, 0.3, [](TrainConfig& c) { only(c, 0, 0, 0, 0, 0, 0, 1.f); }},
        };
        for (const auto& su : setups) {
            TrainConfig cfg = base_cfg;
            su.weights(cfg);
            FitState st(rt, s, cfg, start);
            std::mt19937 rng(11);
            st.rebuild_arap(t1, rng);
            st.gradient(t1, t2);
            std::map<Group, std::vector<float>> g;
            for (const auto& grp : groups)
                g[grp.group] = rt.read(group_buffer(st.gradients(), grp.group), n * (size_t)grp.width);
            auto write = [&](const Direction& v, double h) {
                for (const auto& grp : groups) {
                    const auto& p0 = group_vector(start, grp.group);
                    if (p0.empty()) continue;
                    std::vector<float> p(p0);
                    if (v.count(grp.group))
                        for (size_t i = 0; i < p.size(); ++i) p[i] = (float)(p0[i] + h * v.at(grp.group)[i]);
                    rt.write(group_buffer(st.params(), grp.group), p);
                }
            };
            std::vector<double> norms;
            for (const auto& [grp, gg] : g) {
                double nrm = 0;
                for (float x : gg) nrm += (double)x * x;
                if (nrm > 0) norms.push_back(std::sqrt(nrm));
            }
            std::sort(norms.begin(), norms.end());
            const double median_norm = norms.empty() ? 0 : norms[norms.size() / 2];
            const StepLoss l0 = st.loss(t1, t2);
            CHECK(l0.total() > 0);                          // the term ran
            if (cfg.label_balance > 0 && cfg.w_label > 0) {  // the balance reaches the step: the label loss differs
                TrainConfig plain = cfg;
                plain.label_balance = 0.f;
                FitState sp(rt, s, plain, start);
                const double l_plain = sp.loss(t1, t2).label;
                MESSAGE(std::string(su.name) << ": label loss " << l0.label << ", unbalanced " << l_plain);
                CHECK(std::abs(l0.label - l_plain) > 0.02 * l_plain);
            }
            CHECK(st.loss(t1, t2).total() == l0.total());  // no state changed
            MESSAGE(std::string(su.name) << ": loss " << l0.total() << " (render " << l0.render << " depth " << l0.depth << " flow "
                            << l0.flow << " gflow " << l0.gflow << " gmask " << l0.gmask << " arap " << l0.arap << " label " << l0.label << " smooth " << l0.smooth << ")");
            std::mt19937 dr(101);
            std::vector<double> errors;
            for (int k = 0; k < 4; ++k) {
                Direction v;
                auto rademacher = [&](size_t m) {
                    std::vector<double> r(m);
                    for (auto& x : r) x = (dr() & 1) ? 1.0 : -1.0;
                    return r;
                };
                auto scaled = [&](Group grp, std::vector<double> r) {
                    // Entries of at most 1e-4 (about 0.002 px in the means), smaller where the group's gradient
                    // is large, so that no group outweighs the median one (each contributes). Half random, half
                    // along the gradient's signs: with random signs alone g . v cancels to where the L1 kinks
                    // and the rasterizer's jumps are as large as it.
                    const auto& gg = g.at(grp);
                    double nrm = 0;
                    for (float x : gg) nrm += (double)x * x;
                    nrm = std::sqrt(nrm);
                    const double e = nrm > 0 ? std::min(1e-4, 1e-4 * median_norm / nrm) : 1e-4;
                    for (size_t i = 0; i < r.size(); ++i) r[i] = e * 0.5 * (r[i] + (gg[i] > 0 ? 1.0 : gg[i] < 0 ? -1.0 : 0.0));
                    return r;
                };
                if (su.dirs == Dirs::All) {
                    for (const auto& grp : groups)
                        if (grp.width > 0) v[grp.group] = scaled(grp.group, rademacher(n * grp.width));
                }
                if (su.dirs == Dirs::Depth) {
                    for (Group grp : {Group::Means, Group::PosCoefs}) {
                        const size_t w = grp == Group::Means ? 3 : 3 * (size_t)NB;
                        auto d = scaled(grp, rademacher(n * w));
                        for (size_t i = 0; i < d.size(); ++i)
                            if (i % 3 != 2) d[i] = 0.0;  // z only
                        v[grp] = d;
                    }
                }
                if (su.dirs == Dirs::Motion || su.dirs == Dirs::Total) {
                    auto pc = scaled(Group::PosCoefs, rademacher(n * 3 * NB));
                    std::vector<double> mu(n * 3, 0.0);
                    for (size_t i = 0; i < n; ++i)
                        for (int j = 0; j < NB; ++j)
                            for (int c = 0; c < 3; ++c) mu[3 * i + c] -= b1[j] * pc[(i * NB + j) * 3 + c];
                    v[Group::PosCoefs] = pc;
                    v[Group::Means] = mu;
                }
                if (su.dirs == Dirs::Opacity) v[Group::Opacity] = scaled(Group::Opacity, rademacher(n));
                if (su.dirs == Dirs::Colors || su.dirs == Dirs::Total)
                    v[Group::Colors] = scaled(Group::Colors, rademacher(n * 3));
                if (su.dirs == Dirs::Attributes || su.dirs == Dirs::Total)
                    v[Group::Attributes] = scaled(Group::Attributes, rademacher(n * start.config.attributes()));
                const auto [gv, scale] = dot(v, g);
                auto loss_at = [&](double h) {
                    write(v, h);
                    const double l = st.loss(t1, t2).total();
                    write(v, 0);
                    return l;
                };
                const double lp = loss_at(su.h), lm = loss_at(-su.h), lp3 = loss_at(3 * su.h), lm3 = loss_at(-3 * su.h);
                // A jump of the loss within h on one side (a pixel's alpha crossing 1/255, a transmittance
                // crossing the early stop) adds J / h to that side's one-sided difference: it changes with h
                // (by 2 J / 3h from h to 3h) where the smooth side's hardly does. Such a direction is measured on
                // its smooth side; a gradient that is wrong is off on both sides.
                const double l0t = l0.total();
                const double fp = (lp - l0t) / su.h, fm = (l0t - lm) / su.h;
                const double jp = std::abs(fp - (lp3 - l0t) / (3 * su.h)), jm = std::abs(fm - (l0t - lm3) / (3 * su.h));
                const double spread = std::max(jp, jm), calm = std::min(jp, jm);
                const bool jump = spread > 0.1 * std::max(std::abs(gv), 1e-30) && spread > 8 * calm;
                const double fd = !jump ? (lp - lm) / (2 * su.h) : jp > jm ? fm : fp;
                const double err = std::abs(fd - gv) / std::max(scale, 1e-30);
                errors.push_back(err);
                MESSAGE(std::string(su.name) << " direction " << k << ": g.v " << gv << ", "
                                             << std::string(!jump ? "central" : jp > jm ? "one-sided (-, a jump on +)" : "one-sided (+, a jump on -)")
                                             << " difference " << fd << ", relative error " << err);
                CHECK(scale > 0);
            }
            // Kinks (L1, the sign subgradients, the 2% residual drop, pixels changing) leave some directions a
            // few percent off: the median of the four within 2%, each within 5% (measured: at most 0.9% of
            // the scale; the depth term: see its setup). A term whose gradient is not added is off by about 100%.
            std::sort(errors.begin(), errors.end());
            INFO(std::string(su.name) << ": relative errors " << errors[0] << " " << errors[1] << " " << errors[2] << " " << errors[3]);
            CHECK(0.5 * (errors[1] + errors[2]) < su.tol);
            CHECK(errors[3] < 2.5 * su.tol);
        }
    });
    fs::remove_all(d);
}
