// Owns: the loss kernels' deterministic work-group reduction: three values per work-item summed into
// partials[k*G + g] with one barrier and a fixed-order sum by work-item 0 (a barrier tree costs more on
// CPU devices), and the mean of a term from those partials (the flow term and the per-Gaussian terms). WG
// (the work-group size) is defined by the including file.
#ifndef VGR_GROUP_SUM_H
#define VGR_GROUP_SUM_H

inline void group_sum3(__local float (*red)[WG], const uint lid, float a, float b, float c, const size_t G,
                       const size_t g, __global float* partials) {  // [3,G]
    red[0][lid] = a;
    red[1][lid] = b;
    red[2][lid] = c;
    barrier(CLK_LOCAL_MEM_FENCE);
    if (lid == 0) {
        float s0 = 0.0f, s1 = 0.0f, s2 = 0.0f;
        for (int t = 0; t < WG; ++t) {
            s0 += red[0][t];
            s1 += red[1][t];
            s2 += red[2][t];
        }
        partials[g] = s0;
        partials[G + g] = s1;
        partials[2 * G + g] = s2;
    }
}

// The mean of a term from group_sum3's partials (row 0 its sum, row 1 its count), by one work-group of WG
// (each work-item a strided slice, work-item 0 the WG slices in order: repeatable):
// out[0] = sum / (count max(W, H)), out[1] = count. rs, rc: __local [WG] of the calling kernel.
inline void partials_mean(const uint groups, const int width, const int height, __global const float* partials,
                          __global float* out, __local float* rs, __local float* rc) {
    const uint l = get_local_id(0);
    float s = 0.f, c = 0.f;
    for (uint g = l; g < groups; g += WG) {
        s += partials[g];
        c += partials[groups + g];
    }
    rs[l] = s;
    rc[l] = c;
    barrier(CLK_LOCAL_MEM_FENCE);
    if (l != 0) return;
    s = 0.f, c = 0.f;
    for (int k = 0; k < WG; ++k) s += rs[k], c += rc[k];
    out[0] = c > 0.f ? s / (c * (float)max(width, height)) : 0.f;
    out[1] = c;
}

#endif
