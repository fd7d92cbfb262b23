// Owns: `vgr render` without its command line — a fitted model rendered over a list of (fractional) times,
// optionally from a moved camera, a camera path or as stereo, as colour, depth, alpha, labels, features or
// flow, into a video, a folder of PNG frames, or a folder of raw EXR / .npy / .flo files; every option
// checked before any work, and the output written beside its place and renamed when complete.
#pragma once

#include <string>

namespace vgr::serve {

struct RenderOptions {
    std::string model;            // fit folder or model folder
    std::string output;           // a video file (.mp4, .mov, .m4v, .avi, .mkv) or a folder
    std::string what = "rgb";     // rgb | depth | alpha | label | feature | flow
    std::string format = "png";   // of a folder: png (viewable) | exr | npy | flo (raw; flo for flow only)
    std::string times;            // A:B:STEP (app::parse_times); empty: every frame
    std::string view;             // yaw,pitch,roll,tx,ty,tz
    std::string view_path;        // CSV t,yaw,pitch,roll,tx,ty,tz
    std::string stereo;           // empty | sbs | anaglyph
    double baseline = 2.0;        // degrees of yaw between the eyes
    std::string size;             // WxH; empty: the model's working size
    double fps = 0;               // of a video; 0: the scene's fps divided by the time step
    double flow_max = 0;          // pixels of flow at full colour; 0: the 99th percentile of the first frame
    std::string device;
    bool force = false, quiet = false;
};

struct RenderSummary {
    int frames = 0, width = 0, height = 0;
    double render_seconds = 0;  // the device renders and their read-back only
    double total_seconds = 0;   // everything, encoding and writing included
    std::string device;
};

// Throws InputError (one line) on bad options or input, before anything is written.
RenderSummary render_clip(const RenderOptions& o);

}  // namespace vgr::serve
