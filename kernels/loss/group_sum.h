// Owns: the loss kernels' deterministic work-group reduction: three values per work-item summed into
// partials[k*G + g] with one barrier and a fixed-order sum by work-item 0 (a barrier tree costs more on
// CPU devices). WG (the work-group size) is defined by the including file.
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

#endif
