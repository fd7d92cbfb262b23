// Owns: the libFuzzer target of the model folder reader (load_model, model_folder and fitted_scene_folder in
// src/model/model.cpp): a bundle (fuzz_files.hpp) becomes model.json plus the .npy arrays beside it. The
// reader either refuses the folder with an InputError or returns a model that the rest of vgr can use as
// it is: a configuration the splatting engine accepts, every array of count x width finite floats, and
// its host-side poses computable (sampled_depths, pose_at).
#include <cmath>
#include <cstdint>

#include "fuzz_files.hpp"
#include "model/model.hpp"

using namespace vgr;

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    const fuzz::Bundle b = fuzz::split_bundle(data, size);
    const auto& dir = fuzz::scratch();
    fuzz::write_bundle(b, dir, "model.json");
    fuzz::refuses_cleanly([&] { (void)model_folder(dir.string()); });
    fuzz::refuses_cleanly([&] { (void)fitted_scene_folder(dir.string()); });
    HostModel m;
    if (!fuzz::refuses_cleanly([&] { m = load_model(dir.string()); })) return 0;
    const ModelConfig& c = m.config;
    VGR_FUZZ_REQUIRE(c.width >= 1 && c.height >= 1 && c.width <= 16384 && c.height <= 16384,
                     "a size the engine renders (1..16384)");
    VGR_FUZZ_REQUIRE(c.frames >= 1, "at least one frame");
    VGR_FUZZ_REQUIRE(c.P >= 0 && c.L >= 0 && c.P <= 64 && c.L <= 32 && c.nb() <= 64, "trajectory degrees P + 2L <= 64");
    VGR_FUZZ_REQUIRE(c.labels >= 0 && c.features >= 0 && c.attributes() <= 256, "0..256 attribute channels");
    for (float v : c.background) VGR_FUZZ_REQUIRE(std::isfinite(v), "a finite background");
    VGR_FUZZ_REQUIRE(std::isfinite(c.background_depth), "a finite background depth");
    for (const auto& g : param_groups(c)) {
        const auto& v = group_vector(m, g.group);
        VGR_FUZZ_REQUIRE(v.size() == m.count * (size_t)g.width, std::string(g.name) + " holds count x width values");
        for (float x : v) VGR_FUZZ_REQUIRE(std::isfinite(x), std::string(g.name) + " is finite");
    }
    (void)sampled_depths(m);
    if (m.count > 0) {
        const auto basis = trajectory_basis(c.P, c.L, c.tau(0.5 * (c.frames - 1)));
        const GaussianPose p = pose_at(m, m.count - 1, basis);
        (void)p;
    }
    return 0;
}
