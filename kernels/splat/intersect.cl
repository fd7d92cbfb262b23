// Owns: tile intersection. After the visible Gaussians are sorted by depth (radix_sort.cl on depth keys)
// and their tile counts scanned in that order (scan.cl), emit_intersections writes one entry per
// (Gaussian, covered tile); the entries are then stably sorted by tile id and tile_ranges finds each
// tile's [start, end) in the sorted list.
// Entry k (emission order) has key = tile id, value = k; isect_gid[k] is its Gaussian, and Gaussian g's
// entries are k in [gauss_offset[g], gauss_offset[g] + ntiles[g]) — the backward's per-entry gradient
// records are summed per Gaussian over exactly that range, in a fixed order.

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
    for (int ty = r.y; ty < r.w; ++ty)
        for (int tx = r.x; tx < r.z && k < cap; ++tx) {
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
