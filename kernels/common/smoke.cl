// Owns: a trivial kernel used by the runtime's tests and `vgr devices` smoke checks.
// One work-item adds a[i] + b[i] into c[i].
__kernel void add_f32(__global const float* a,  // [n]
                      __global const float* b,  // [n]
                      __global float* c,        // [n]
                      const uint n) {
    const uint i = get_global_id(0);
    if (i < n) c[i] = a[i] + b[i];
}
