// Owns: how the backward rasterizers store an entry's gradient record (layout in
// common/splat_constants.h): written once at the entry's emission index (GRAD_ATOMIC=0, deterministic), or
// added atomically into its Gaussian's accumulator [N,REC] (GRAD_ATOMIC=1; native or CAS, atomics.h).
// Split by channel groups (REC_GROUPS > 1, records only): a record's REC floats live in REC_GROUPS buffers so
// that none passes the device's largest allocation: group 0 [M,REC0] holds the first VGR_REC_EXTRAS floats
// and extra channels [0, REC_CG), group q = 1..3 [M,REC_CG] channels [q REC_CG, (q + 1) REC_CG) (the last
// group may use fewer). REC_PTR(b0, b1, b2, b3, row, c) is component c of record `row`; the kernels take
// the four buffers (unused ones may repeat b0). The values are the same for any split.
#ifndef VGR_GRAD_RECORD_H
#define VGR_GRAD_RECORD_H

#include "common/atomics.h"
#include "common/splat_constants.h"

#ifndef GRAD_ATOMIC
#define GRAD_ATOMIC 0
#endif
// The attached extra channels [ATT0, ATT0 + NATT) of both backward rasterizers (SplatConfig::attached_*;
// NATT1: an array size that is never 0).
#ifndef ATT0
#define ATT0 0
#endif
#ifndef NATT
#define NATT 0
#endif
#define NATT1 (NATT > 0 ? NATT : 1)
#define REC (VGR_REC_EXTRAS + CHANNELS)
#ifndef REC_GROUPS
#define REC_GROUPS 1
#endif
#ifndef REC_CG
#define REC_CG CHANNELS
#endif
#define REC0 (VGR_REC_EXTRAS + ((CHANNELS) < (REC_CG) ? (CHANNELS) : (REC_CG)))
#if REC_GROUPS > 1
#define REC_GROUP(c) (((c) - VGR_REC_EXTRAS) / REC_CG)
#define REC_PTR(b0, b1, b2, b3, row, c)                                                                       \
    ((c) < VGR_REC_EXTRAS + REC_CG                                                                            \
         ? (b0) + (size_t)(row) * REC0 + (c)                                                                  \
         : (REC_GROUP(c) == 1 ? (b1) : REC_GROUP(c) == 2 ? (b2) : (b3)) + (size_t)(row) * REC_CG +             \
               ((c) - VGR_REC_EXTRAS) % REC_CG)
#else
#define REC_PTR(b0, b1, b2, b3, row, c) ((b0) + (size_t)(row) * REC0 + (c))
#endif
// Component c of record `row` of the kernel's record buffers (records, records1..3) takes v.
#if GRAD_ATOMIC
#define PUT(row, c, v) atomic_add_f(REC_PTR(records, records1, records2, records3, row, c), (v))
#else
#define PUT(row, c, v) *REC_PTR(records, records1, records2, records3, row, c) = (v)
#endif
#define ZERO_RECORD(row) \
    for (int c_ = 0; c_ < REC; ++c_) *REC_PTR(records, records1, records2, records3, row, c_) = 0.f

#endif
