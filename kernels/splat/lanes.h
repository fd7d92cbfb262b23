// Owns: the SIMD segment the CPU ("tile") rasterizers work in. A tile row of VGR_TILE_SIZE pixels is NSEG
// segments of LW lanes (lane = column); an entry touches only the segments its alpha >= 1/255 box reaches,
// so a Gaussian a few pixels wide costs one segment, not the whole row. LW is given by the host (-DLW=8 or
// 16: the device's preferred float vector width); VF/VI/VU are the float/int/uint vectors of LW lanes.
#ifndef VGR_LANES_H
#define VGR_LANES_H

#include "common/splat_constants.h"

#ifndef LW
#define LW 8
#endif
#define NSEG (VGR_TILE_SIZE / LW)

#if LW == 8
#define VF float8
#define VI int8
#define VU uint8
#define VLOAD vload8
#define VSTORE vstore8
#define LANE_X ((float8)(0.f, 1.f, 2.f, 3.f, 4.f, 5.f, 6.f, 7.f))
// Whether any lane of a mask (lanes 0 or -1) is set: narrowed to bytes and read as one integer, so that it
// is one test (an OR of the lanes became a branch per lane).
inline bool seg_any(int8 m) { return as_ulong(convert_char8(m)) != 0ul; }
inline float hsum_vf(float8 v) {
    const float4 b = v.lo + v.hi;
    const float2 c = b.lo + b.hi;
    return c.x + c.y;
}
#elif LW == 16
#define VF float16
#define VI int16
#define VU uint16
#define VLOAD vload16
#define VSTORE vstore16
#define LANE_X ((float16)(0.f, 1.f, 2.f, 3.f, 4.f, 5.f, 6.f, 7.f, 8.f, 9.f, 10.f, 11.f, 12.f, 13.f, 14.f, 15.f))
inline bool seg_any(int16 m) {
    const ulong2 b = as_ulong2(convert_char16(m));
    return (b.x | b.y) != 0ul;
}
inline float hsum_vf(float16 v) {
    const float8 a = v.lo + v.hi;
    const float4 b = a.lo + a.hi;
    const float2 c = b.lo + b.hi;
    return c.x + c.y;
}
#else
#error "LW must be 8 or 16"
#endif

// A sigma past which op exp(-sigma) < 1/255 for sure (ln(255 op) with a margin far above float rounding,
// at most VGR_SIGMA_CUT): the rasterizers skip the exp of a segment with no lane inside it, which changes
// nothing (those lanes fail the 1/255 test).
inline float sigma_cut(float op) { return fmin(VGR_SIGMA_CUT, log(255.f * op) * 1.01f + 0.01f); }

// The rows [*r_lo, *r_hi) of a block of `rows` rows starting at image row y0 that the rows mu_y +- ext_y
// reach.
inline void row_span(float mu_y, float ext_y, int y0, int rows, int* r_lo, int* r_hi) {
    *r_lo = max(0, (int)ceil(mu_y - ext_y) - y0);
    *r_hi = min(rows, (int)floor(mu_y + ext_y) - y0 + 1);
}

// The segments [*s_lo, *s_hi] of a tile row starting at column x0 that the columns mu_x +- ext_x reach
// (*s_lo > *s_hi: none).
inline void seg_span(float mu_x, float ext_x, int x0, int* s_lo, int* s_hi) {
    const int c_lo = max(0, (int)ceil(mu_x - ext_x) - x0);
    const int c_hi = min(VGR_TILE_SIZE - 1, (int)floor(mu_x + ext_x) - x0);
    *s_lo = c_lo / LW;
    *s_hi = c_hi < 0 ? -1 : c_hi / LW;
}

#endif
