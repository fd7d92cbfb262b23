// Owns: the per-Gaussian sums of the backward's gradient records, apart from project_backward (the CPU
// devices' layout, SplatConfig::records_apart). One work-item per ROWS consecutive Gaussians walks their
// entries, which lie one after another in emission order, and adds each Gaussian's records in that order
// into its row of `sums`: the same sums, bit for bit, as project_backward's own loop, but read as one
// stream (with a work-item per Gaussian PoCL vectorised the loop across Gaussians, each lane a gather).
// Defines: CHANNELS, REC_GROUPS / REC_CG (the records' split, grad_record.h), ROWS.
#include "splat/grad_record.h"

#ifndef ROWS
#define ROWS 32
#endif

__kernel void sum_records(const uint n, const uint cap,
                          __global const uint* ntiles,        // [N]
                          __global const uint* gauss_offset,  // [N]
                          __global const float* records,      // [M,REC0] (grad_record.h)
                          __global const float* records1,     // [M,REC_CG] channel groups 1..3
                          __global const float* records2,     //   (REC_GROUPS > 1; else unused)
                          __global const float* records3,
                          __global float* sums) {             // [N,REC]
    const uint i0 = get_global_id(0) * ROWS;
    const uint i1 = min(n, i0 + ROWS);
    for (uint i = i0; i < i1; ++i) {
        float r[REC];
        for (int c = 0; c < REC; ++c) r[c] = 0.f;
        const uint cnt = ntiles[i], off = gauss_offset[i];
        for (uint e = 0; e < cnt && off + e < cap; ++e)  // entries past the capacity were dropped
            for (int c = 0; c < REC; ++c) r[c] += *REC_PTR(records, records1, records2, records3, off + e, c);
        for (int c = 0; c < REC; ++c) sums[(size_t)i * REC + c] = r[c];
    }
}
