// Owns: how the backward rasterizers store an entry's gradient record (layout in
// common/splat_constants.h): written once at the entry's emission index (GRAD_ATOMIC=0, deterministic), or
// added atomically into its Gaussian's accumulator [N,REC] (GRAD_ATOMIC=1; native or CAS, atomics.h).
#ifndef VGR_GRAD_RECORD_H
#define VGR_GRAD_RECORD_H

#include "common/atomics.h"
#include "common/splat_constants.h"

#ifndef GRAD_ATOMIC
#define GRAD_ATOMIC 0
#endif
#define REC (VGR_REC_EXTRAS + CHANNELS)
#if GRAD_ATOMIC
#define PUT(rec, c, v) atomic_add_f((rec) + (c), (v))
#else
#define PUT(rec, c, v) (rec)[c] = (v)
#endif

#endif
