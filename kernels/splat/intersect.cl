// Owns: tile intersection. After the visible Gaussians are sorted by depth (radix_sort.cl on depth keys)
// and their tile counts scanned in that order (scan.cl), emit_intersections writes one entry per
// (Gaussian, tile of its rectangle that its alpha >= 1/255 ellipse reaches: splat/projection.h); the
// entries are then stably sorted by tile id and tile_ranges finds each tile's [start, end) in the sorted list.
// Entry k (emission order) has key = tile id, value = k; isect_gid[k] is its Gaussian, and Gaussian g's
// entries are k in [gauss_offset[g], gauss_offset[g] + ntiles[g]) — the backward's per-entry gradient
// records are summed per Gaussian over exactly that range, in a fixed order. gather_entries then copies
// what the CPU ("tile") rasterizers read of each entry's Gaussian into one row per sorted entry.
#include "splat/entry.h"
#include "splat/projection.h"

__kernel void gather_tile_counts(const uint n,
                                 __global const uint* depth_order,  // [N] Gaussian index by increasing depth
                                 __global const uint* ntiles,       // [N]
                                 __global uint* counts) {           // [N] ntiles in depth order
    const uint s = get_global_id(0);
    if (s < n) counts[s] = ntiles[depth_order[s]];
}

// Entries at k >= cap are dropped (the host grows the capacity when the count it reads later exceeds it).
__kernel void emit_intersections(const uint n, const int tiles_x, const uint cap,
                                 __global const uint* depth_order,  // [N]
                                 __global const uint* offsets,      // [N] exclusive scan of counts
                                 __global const int* rect,          // [N,4]
                                 __global const uint* tile_mask,    // [N] (project_forward)
                                 __global const float* uv,          // [N,2]
                                 __global const float* conic,       // [N,3]
                                 __global const float* opacity,     // [N]
                                 __global uint* isect_tile,         // [M] key: tile id
                                 __global uint* isect_k,            // [M] value: emission index
                                 __global uint* isect_gid,          // [M] Gaussian of entry k
                                 __global uint* gauss_offset) {     // [N] first entry of Gaussian g
    const uint s = get_global_id(0);
    if (s >= n) return;
    const uint g = depth_order[s];
    uint k = offsets[s];
    gauss_offset[g] = k;
    const int4 r = vload4(g, rect);
    const int rw = r.z - r.x;
    if (rw * (r.w - r.y) <= VGR_MASK_TILES) {  // the tiles project_forward found reached
        for (uint mask = tile_mask[g]; mask != 0u && k < cap; mask &= mask - 1u) {
            const int b = (int)popcount((mask & (0u - mask)) - 1u);  // the lowest set bit
            isect_tile[k] = (uint)((r.y + b / rw) * tiles_x + r.x + b % rw);
            isect_k[k] = k;
            isect_gid[k] = g;
            ++k;
        }
        return;
    }
    const float2 mu = vload2(g, uv);
    const float3 co = vload3(g, conic);
    const float2 inv = conic_inv(co);
    const float reach = alpha_reach(opacity[g]);
    for (int ty = r.y; ty < r.w; ++ty)
        for (int tx = r.x; tx < r.z && k < cap; ++tx) {
            if (!splat_reaches_tile(mu, co, inv, reach, tx, ty)) continue;  // as project_forward counted
            isect_tile[k] = (uint)(ty * tiles_x + tx);
            isect_k[k] = k;
            isect_gid[k] = g;
            ++k;
        }
}

// Keys >= tiles mark unused entries (they sort last).
__kernel void tile_ranges(const uint m, const uint tiles,
                          __global const uint* sorted_tile,  // [M]
                          __global uint* ranges) {           // [tiles,2] start,end (pre-zeroed)
    const uint p = get_global_id(0);
    if (p >= m) return;
    const uint t = sorted_tile[p];
    if (t >= tiles) return;
    if (p == 0 || sorted_tile[p - 1] != t) ranges[2 * t] = p;
    if (p == m - 1 || sorted_tile[p + 1] != t) ranges[2 * t + 1] = p + 1;
}

// The tile rasterizers' (rasterize_fwd_tile.cl, rasterize_bwd_tile.cl) per-entry stream, in two steps:
// pack_splats copies what the rasterizers read of each Gaussian into one 64-byte row (splat/entry.h), then
// gather_entries copies the row of each sorted entry's Gaussian into the entry's row. A tile's walk then
// reads its entries in order: three dependent gathers per entry (sorted_k -> isect_gid -> the Gaussian's
// arrays) stalled the CPU rasterizers for a fifth of their time. Defines: CHANNELS (pack_splats).
__kernel void pack_splats(const uint n,
                          __global const float* uv,          // [N,2]
                          __global const float* extent,      // [N,2]
                          __global const float* conic,       // [N,3]
                          __global const float* opacity,     // [N]
                          __global const float* colors,      // [N,3]
                          __global const float* depth,       // [N]
                          __global const float* extras,      // [N,C]
                          __global float* rows) {            // [N,16] (splat/entry.h)
    const uint g = get_global_id(0);
    if (g >= n) return;
    const float2 mu = vload2(g, uv), ext = vload2(g, extent);
    const float3 co = vload3(g, conic), col = vload3(g, colors);
    float3 ex = (float3)(0.f, 0.f, 0.f);
#if CHANNELS > 0 && CHANNELS <= VGR_ENTRY_EXTRAS
    ex.x = extras[(size_t)g * CHANNELS];
#if CHANNELS > 1
    ex.y = extras[(size_t)g * CHANNELS + 1];
#endif
#if CHANNELS > 2
    ex.z = extras[(size_t)g * CHANNELS + 2];
#endif
#endif
    vstore16((float16)(mu.x, mu.y, ext.x, ext.y, co.x, co.y, co.z, opacity[g], col.x, col.y, col.z, depth[g],
                       as_float(g), ex.x, ex.y, ex.z),
             g, rows);
}

__kernel void gather_entries(const uint m, const uint tiles,
                             __global const uint* sorted_tile,  // [M]
                             __global const uint* sorted_k,     // [M]
                             __global const uint* isect_gid,    // [M]
                             __global const float* rows,        // [N,16] pack_splats
                             __global float* entries) {         // [M,16] (splat/entry.h)
    const uint p = get_global_id(0);
    if (p >= m || sorted_tile[p] >= tiles) return;
    vstore16(vload16(isect_gid[sorted_k[p]], rows), p, entries);
}
