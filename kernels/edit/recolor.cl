// Owns: the device side of the appearance re-fit of `vgr edit` (docs/editing.md): the squared error of a
// rendered frame against its target (forward), its gradient (backward, separate), and the gradient mask
// that lets only the selected Gaussians' colours move. The loss is L = scale * sum_{c,p} (x - y)^2 with the
// host's scale (1 / 3HW). No local memory; nothing saved between forward and backward (both read x and y).

// Forward. One work-item per pixel p of n = H*W: err[p] = sum over the 3 channels of (x - y)^2 (the host
// sums err and multiplies by scale).
__kernel void recolor_error(const uint n,
                            __global const float* x,   // [3,H,W] rendered
                            __global const float* y,   // [3,H,W] target
                            __global float* err) {     // [H,W]
    const uint p = get_global_id(0);
    if (p >= n) return;
    float e = 0.f;
    for (uint c = 0; c < 3; ++c) {
        const float d = x[c * n + p] - y[c * n + p];
        e += d * d;
    }
    err[p] = e;
}

// Backward. One work-item per value i of 3n: v_x[i] = dL/dx[i] = 2 scale (x[i] - y[i]).
__kernel void recolor_error_bwd(const uint n3, const float scale,
                                __global const float* x,   // [3,H,W] rendered
                                __global const float* y,   // [3,H,W] target
                                __global float* v_x) {     // [3,H,W]
    const uint i = get_global_id(0);
    if (i >= n3) return;
    v_x[i] = 2.f * scale * (x[i] - y[i]);
}

// One work-item per value of the row-major [N,width] gradient: zeroed in the rows of unselected Gaussians
// (so Adam leaves their values where they are), kept in the others.
__kernel void recolor_mask_rows(const uint n, const int width,
                                __global const uchar* selected,   // [N] 1 = may change
                                __global float* v) {              // [N,width]
    const uint i = get_global_id(0);
    if (i >= n * (uint)width) return;
    if (!selected[i / (uint)width]) v[i] = 0.f;
}
