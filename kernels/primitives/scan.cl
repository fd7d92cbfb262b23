// Owns: exclusive prefix sum of uint arrays, chunked: work-item t of NT owns the contiguous chunk
// [t*chunk, min(n, (t+1)*chunk)). Three launches: chunk sums, a one-work-group scan of the NT sums (which
// also writes the total), chunk rescan. Deterministic, no atomics, any work-group size; in place is allowed.

__kernel void scan_chunk_sums(const uint n, const uint chunk,
                              __global const uint* in,  // [n]
                              __global uint* sums) {    // [NT]
    const uint t = get_global_id(0);
    const uint b = t * chunk, e = min(n, b + chunk);
    uint acc = 0;
    for (uint i = b; i < e; ++i) acc += in[i];
    sums[t] = acc;
}

// One work-group of SCAN_WG work-items (a power of two): sums[] becomes its exclusive scan; total[0] = sum of
// all. Work-item l owns the contiguous slice [l*per, (l+1)*per) of the NT sums; the slices' totals are scanned
// in local memory (Hillis-Steele), then each slice is rewritten. Integer sums: the result does not depend on
// the order.
#ifndef SCAN_WG
#define SCAN_WG 64
#endif
__kernel void scan_sums_group(const uint nt,
                              __global uint* sums,    // [NT]
                              __global uint* total) { // [1]
    __local uint part[SCAN_WG];
    const uint l = get_local_id(0);
    const uint per = (nt + SCAN_WG - 1) / SCAN_WG;
    const uint b = min(nt, l * per), e = min(nt, b + per);
    uint acc = 0;
    for (uint i = b; i < e; ++i) acc += sums[i];
    part[l] = acc;
    barrier(CLK_LOCAL_MEM_FENCE);
    for (uint off = 1; off < SCAN_WG; off <<= 1) {
        const uint add = l >= off ? part[l - off] : 0u;
        barrier(CLK_LOCAL_MEM_FENCE);
        part[l] += add;
        barrier(CLK_LOCAL_MEM_FENCE);
    }
    uint run = part[l] - acc;  // exclusive offset of this slice
    for (uint i = b; i < e; ++i) {
        const uint x = sums[i];
        sums[i] = run;
        run += x;
    }
    if (l == SCAN_WG - 1) total[0] = part[l];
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
