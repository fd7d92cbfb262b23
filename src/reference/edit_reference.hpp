// Owns: the plain double-precision CPU reference of the appearance re-fit's kernels (kernels/edit/recolor.cl):
// the per-pixel squared error, its gradient and the row mask of the colour gradient. Nothing but the formulas,
// written independently of the kernels; used only by tests.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

namespace vgr::ref {

// err [H,W]: sum over the 3 channels of (x - y)^2, x and y planar [3,H,W] (hw = H W).
std::vector<double> recolor_error(const std::vector<double>& x, const std::vector<double>& y, size_t hw);
// v_x [3,H,W] = d(scale * sum (x - y)^2) / dx.
std::vector<double> recolor_error_grad(const std::vector<double>& x, const std::vector<double>& y, double scale);
// v [N,width] with the rows of unselected Gaussians set to 0.
std::vector<double> mask_rows(const std::vector<double>& v, const std::vector<uint8_t>& selected, int width);

}  // namespace vgr::ref
