// Owns: the formulas of edit_reference.hpp.
#include "reference/edit_reference.hpp"

namespace vgr::ref {

std::vector<double> recolor_error(const std::vector<double>& x, const std::vector<double>& y, size_t hw) {
    std::vector<double> err(hw, 0.0);
    for (size_t c = 0; c < 3; ++c)
        for (size_t p = 0; p < hw; ++p) {
            const double d = x[c * hw + p] - y[c * hw + p];
            err[p] += d * d;
        }
    return err;
}

std::vector<double> recolor_error_grad(const std::vector<double>& x, const std::vector<double>& y, double scale) {
    std::vector<double> g(x.size());
    for (size_t i = 0; i < x.size(); ++i) g[i] = 2.0 * scale * (x[i] - y[i]);
    return g;
}

std::vector<double> mask_rows(const std::vector<double>& v, const std::vector<uint8_t>& selected, int width) {
    std::vector<double> out = v;
    for (size_t i = 0; i < selected.size(); ++i)
        if (!selected[i])
            for (int k = 0; k < width; ++k) out[i * (size_t)width + k] = 0.0;
    return out;
}

}  // namespace vgr::ref
