// Owns: atomic float addition on global memory. Native where the device reports cl_ext_float_atomics'
// global fp32 add (the host then builds with -cl-std=CL3.0 and defines VGR_HAS_FLOAT_ATOMIC_ADD=1);
// otherwise a compare-and-swap loop on the float's bits (OpenCL 1.1 core 32-bit atomics).
#ifndef VGR_ATOMICS_H
#define VGR_ATOMICS_H

#if VGR_HAS_FLOAT_ATOMIC_ADD && defined(__opencl_c_ext_fp32_global_atomic_add)
inline void atomic_add_f(volatile __global float* p, float v) {
    atomic_fetch_add_explicit((volatile __global atomic_float*)p, v, memory_order_relaxed, memory_scope_device);
}
#else
inline void atomic_add_f(volatile __global float* p, float v) {
    if (v == 0.f) return;
    volatile __global uint* u = (volatile __global uint*)p;
    uint old = *u, assumed;
    do {
        assumed = old;
        old = atomic_cmpxchg(u, assumed, as_uint(as_float(assumed) + v));
    } while (old != assumed);
}
#endif

#endif
