// Owns: the layout of the tile rasterizers' per-entry rows (pack_splats and gather_entries in intersect.cl
// write them): entry p of the tile-sorted list is 16 floats, read with one vload16 —
//   s0 s1 uv, s2 s3 the alpha >= 1/255 box's half-sizes, s4 s5 s6 conic, s7 opacity, s8 s9 sa colour,
//   sb depth, sc the Gaussian's index (as_float of the uint), sd se sf its extra channels when there are at
//   most VGR_ENTRY_EXTRAS of them (else unused, and the rasterizers read extras [N,C] by the index).
#ifndef VGR_ENTRY_H
#define VGR_ENTRY_H
#define VGR_ENTRY_FLOATS 16
#define VGR_ENTRY_EXTRAS 3
#ifdef __OPENCL_VERSION__
#include "common/splat_constants.h"
#define ENTRY_UV(en) ((en).s01)
#define ENTRY_EXT(en) ((en).s23)
#define ENTRY_CONIC(en) ((en).s456)
#define ENTRY_OPACITY(en) ((en).s7)
#define ENTRY_COLOR(en) ((en).s89a)
#define ENTRY_DEPTH(en) ((en).sb)
#define ENTRY_GID(en) as_uint((en).sc)
// Extra channel c of the entry's Gaussian (c a constant after unrolling).
#if CHANNELS <= VGR_ENTRY_EXTRAS
#define ENTRY_EXTRA(en, c, extras) ((c) == 0 ? (en).sd : (c) == 1 ? (en).se : (en).sf)
#else
#define ENTRY_EXTRA(en, c, extras) ((extras)[(size_t)ENTRY_GID(en) * CHANNELS + (c)])
#endif
#endif
#endif
