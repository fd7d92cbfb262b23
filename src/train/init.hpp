// Owns: the initialisation of a fit — the model configuration of a scene under the fit options, and the
// initial Gaussians from the scene's priors (init.cpp).
#pragma once

#include <string>
#include <vector>

#include "host/runtime.hpp"
#include "model/model.hpp"
#include "train/config.hpp"
#include "train/scene.hpp"

namespace vgr {

// The model configuration a fit of scene `s` uses: its size and frames, the trajectory basis, the label and
// feature channels the options switch on, the backgrounds (depth behind the lifted scene with a depth prior).
ModelConfig model_config(const Scene& s, const TrainConfig& cfg);

// Initial model from a scene: lifted tracks fitted by least squares (CLBlast), else depth-lifted pixels,
// else the paper's random box.
// The scene's depth prior lifted to the Gaussians' z as the initialisation lifts it ([T] of [H,W]): the
// masks' layered depth exactly (objects 0.5, background 2, occluders 0.1), a depth prior by the clip's 2nd and
// 98th percentiles onto [0.5, 2]; empty without a depth prior.
std::vector<std::vector<float>> lifted_depths(const Scene& s);

HostModel initialise_model(Runtime& rt, const Scene& scene, const TrainConfig& cfg, std::string* how = nullptr);

}  // namespace vgr
