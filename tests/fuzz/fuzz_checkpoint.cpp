// Owns: the libFuzzer target of the checkpoint reader's host side (src/train/checkpoint.cpp): a bundle
// (fuzz_files.hpp) becomes a checkpoint folder — state.json, model/model.json and the model's arrays — and
// goes through what `vgr fit --resume` reads before it touches a device, in its order: find_checkpoint,
// read_checkpoint_state, checkpoint_config (+ validate), check_resume_config, check_resume_scene and
// read_checkpoint. Each step either refuses with an InputError or returns what the fit relies on: a step
// >= 0, a model of `gaussians` rows, a frame order that is empty or a permutation of the frames, a usable
// generator.
#include <cstdint>
#include <vector>

#include "fuzz_files.hpp"
#include "train/checkpoint.hpp"

using namespace vgr;

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    const fuzz::Bundle b = fuzz::split_bundle(data, size);
    const auto& out = fuzz::scratch();
    const auto dir = out / "checkpoint";
    fuzz::write_bundle(b, dir, "state.json");
    std::filesystem::path found;
    if (!fuzz::refuses_cleanly([&] { found = find_checkpoint(out); })) return 0;
    VGR_FUZZ_REQUIRE(found == dir, "find_checkpoint takes checkpoint/ when its state.json is there");
    nlohmann::json state;
    if (!fuzz::refuses_cleanly([&] { state = read_checkpoint_state(dir); })) return 0;
    fuzz::refuses_cleanly([&] {
        const TrainConfig was = checkpoint_config(state, dir);
        was.validate();
        check_resume_config(was, was);
        check_resume_config(was, TrainConfig{});
    });
    // The identity of the scene the corpus' checkpoints were made on (fuzz_make_corpus.cpp).
    const nlohmann::json identity = {{"width", 8}, {"height", 6}, {"frames", 3}, {"scene_json_crc32", "00000000"}};
    fuzz::refuses_cleanly([&] { check_resume_scene(state, identity, "scene"); });
    Checkpoint c;
    if (!fuzz::refuses_cleanly([&] { c = read_checkpoint(dir); })) return 0;
    VGR_FUZZ_REQUIRE(c.step >= 0, "a step >= 0");
    VGR_FUZZ_REQUIRE(c.model.count == state.at("gaussians").get<size_t>(), "the model holds the recorded Gaussians");
    const int T = c.model.config.frames;
    if (!c.order.empty()) {
        VGR_FUZZ_REQUIRE((int)c.order.size() == T, "one entry per frame");
        std::vector<bool> seen((size_t)T, false);
        for (int v : c.order) {
            VGR_FUZZ_REQUIRE(v >= 0 && v < T && !seen[(size_t)v], "a permutation of the frames");
            seen[(size_t)v] = true;
        }
    }
    for (const auto& g : param_groups(c.model.config))
        VGR_FUZZ_REQUIRE(group_vector(c.model, g.group).size() == c.model.count * (size_t)g.width,
                         std::string(g.name) + " holds count x width values");
    (void)c.rng();
    return 0;
}
