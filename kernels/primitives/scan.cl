// Owns: exclusive prefix sum of uint arrays, chunked: work-item t of NT owns the contiguous chunk
// [t*chunk, min(n, (t+1)*chunk)). Three launches: chunk sums, one serial scan of the NT sums (which also
// writes the total), chunk rescan. Deterministic, no atomics, any work-group size; in place is allowed.

__kernel void scan_chunk_sums(const uint n, const uint chunk,
                              __global const uint* in,  // [n]
                              __global uint* sums) {    // [NT]
    const uint t = get_global_id(0);
    const uint b = t * chunk, e = min(n, b + chunk);
    uint acc = 0;
    for (uint i = b; i < e; ++i) acc += in[i];
    sums[t] = acc;
}

// One work-item: sums[] becomes its exclusive scan; total[0] = sum of all.
__kernel void scan_sums_serial(const uint nt,
                               __global uint* sums,    // [NT]
                               __global uint* total) { // [1]
    if (get_global_id(0) != 0) return;
    uint acc = 0;
    for (uint t = 0; t < nt; ++t) {
        const uint x = sums[t];
        sums[t] = acc;
        acc += x;
    }
    total[0] = acc;
}

__kernel void scan_chunk_apply(const uint n, const uint chunk,
                               __global const uint* in,    // [n]
                               __global const uint* sums,  // [NT] exclusive chunk offsets
                               __global uint* out) {       // [n] may alias in
    const uint t = get_global_id(0);
    const uint b = t * chunk, e = min(n, b + chunk);
    uint acc = sums[t];
    for (uint i = b; i < e; ++i) {
        const uint x = in[i];
        out[i] = acc;
        acc += x;
    }
}
