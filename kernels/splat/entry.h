// Owns: the layout of the tile rasterizers' per-entry rows (gather_entries in intersect.cl writes them):
// entry p of the tile-sorted list is 16 floats, read with one vload16 —
//   s0 s1 uv, s2 s3 the alpha >= 1/255 box's half-sizes, s4 s5 s6 conic, s7 opacity, s8 s9 sa colour,
//   sb depth, sc the Gaussian's index and sd the entry's emission index (as_float of the uints), se sf unused.
#ifndef VGR_ENTRY_H
#define VGR_ENTRY_H
#define VGR_ENTRY_FLOATS 16
#define ENTRY_UV(en) ((en).s01)
#define ENTRY_EXT(en) ((en).s23)
#define ENTRY_CONIC(en) ((en).s456)
#define ENTRY_OPACITY(en) ((en).s7)
#define ENTRY_COLOR(en) ((en).s89a)
#define ENTRY_DEPTH(en) ((en).sb)
#define ENTRY_GID(en) as_uint((en).sc)
#define ENTRY_K(en) as_uint((en).sd)
#endif
