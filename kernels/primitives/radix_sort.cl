// Owns: one pass of a stable LSD radix sort of (uint key, uint value) pairs on RADIX_BITS bits at `shift`.
// Work-item t of NT owns the contiguous chunk [t*chunk, min(n, (t+1)*chunk)) and walks it in order, so the
// pass is stable and deterministic without atomics. counts/offsets are digit-major: [digit * NT + t].
// Between radix_count and radix_scatter the host runs the exclusive scan (scan.cl) over counts.
#ifndef RADIX_BITS
#define RADIX_BITS 4
#endif
#define RADIX_DIGITS (1 << RADIX_BITS)

__kernel void radix_count(const uint n, const uint chunk, const uint shift,
                          __global const uint* keys,  // [n]
                          __global uint* counts) {    // [DIGITS * NT]
    const uint t = get_global_id(0), nt = get_global_size(0);
    uint hist[RADIX_DIGITS];
    for (int d = 0; d < RADIX_DIGITS; ++d) hist[d] = 0;
    const uint b = t * chunk, e = min(n, b + chunk);
    for (uint i = b; i < e; ++i) hist[(keys[i] >> shift) & (RADIX_DIGITS - 1)]++;
    for (int d = 0; d < RADIX_DIGITS; ++d) counts[d * nt + t] = hist[d];
}

__kernel void radix_scatter(const uint n, const uint chunk, const uint shift,
                            __global const uint* keys_in,   // [n]
                            __global const uint* vals_in,   // [n]
                            __global const uint* offsets,   // [DIGITS * NT] exclusive scan of counts
                            __global uint* keys_out,        // [n]
                            __global uint* vals_out) {      // [n]
    const uint t = get_global_id(0), nt = get_global_size(0);
    uint off[RADIX_DIGITS];
    for (int d = 0; d < RADIX_DIGITS; ++d) off[d] = offsets[d * nt + t];
    const uint b = t * chunk, e = min(n, b + chunk);
    for (uint i = b; i < e; ++i) {
        const uint k = keys_in[i];
        const uint pos = off[(k >> shift) & (RADIX_DIGITS - 1)]++;
        keys_out[pos] = k;
        vals_out[pos] = vals_in[i];
    }
}
