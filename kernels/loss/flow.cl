// Owns: the flow / track reprojection loss (METHOD.md). For the query points of frame t1 (tracks of query
// frame t1, [T,N,4]: x, y, visible, confidence), the rendered position-at-t2 channels (extras planes 0, 1)
// at the query pixel, divided by the pixel's alpha (the channels blend with weights that sum to alpha, so
// u / alpha is the weighted mean position of what is drawn there; alpha is a constant of this loss, as
// attribute channels detach opacity), are compared with where the track is at t2: residual
// r = (|du| + |dv|) / 2, only where alpha >= min_alpha, weight
// w = confidence(t2) exp(-2 |t2 - t1| / T); only points visible at t1 and t2; the worst 2% of the valid
// residuals are dropped; L = sum w r / (kept points) / max(H, W). Three launches: residuals (and sort
// keys), the threshold and the sums (one work-item, fixed order), the gradient scatter (one work-item, in
// point order: several query points can share a pixel, e.g. imported tracks at a smaller working size).

__kernel void flow_residuals(const uint npts, const int width, const int height, const int t1, const int t2,
                             __global const float* tracks,    // [T,N,4] of query frame t1
                             __global const float* extras,    // [C,H,W] rendered; planes 0,1 = u2, v2
                             __global const float* alpha,     // [H,W] rendered
                             const float min_alpha,
                             __global float* resid,           // [N] residual, or -1 when not valid
                             __global uint* keys,             // [N] sortable residual bits (~0 invalid)
                             __global uint* index) {          // [N] identity (the sort's values)
    const uint n = get_global_id(0);
    if (n >= npts) return;
    index[n] = n;
    const float4 a = vload4((size_t)t1 * npts + n, tracks);
    const float4 b = vload4((size_t)t2 * npts + n, tracks);
    const int px = (int)rint(a.x), py = (int)rint(a.y);
    float r = -1.f;
    if (a.z > 0.5f && b.z > 0.5f && px >= 0 && py >= 0 && px < width && py < height) {
        const int pix = py * width + px;
        const float al = alpha[pix];
        if (al >= min_alpha) {
            const float du = extras[pix] / al - b.x, dv = extras[width * height + pix] / al - b.y;
            r = 0.5f * (fabs(du) + fabs(dv));
        }
    }
    resid[n] = r;
    keys[n] = r >= 0.f ? as_uint(r) : 0xffffffffu;
}

// One work-item: threshold at the 98% rank of the valid residuals (sorted keys), then sums in point order.
// out: [0] loss (before the weight), [1] kept points, [2] threshold, [3] valid points.
__kernel void flow_reduce(const uint npts, const int width, const int height, const int t1, const int t2,
                          const int frames,
                          __global const float* tracks,      // [T,N,4]
                          __global const uint* sorted_keys,  // [N]
                          __global const float* resid,       // [N]
                          __global float* out) {             // [4]
    if (get_global_id(0) != 0) return;
    uint valid = 0;
    while (valid < npts && sorted_keys[valid] != 0xffffffffu) ++valid;
    float thr = -1.f;
    if (valid > 0) {
        uint k = (uint)floor(0.98f * (float)valid);
        if (k >= valid) k = valid - 1;
        thr = as_float(sorted_keys[k]);
    }
    const float decay = exp(-2.f * fabs((float)(t2 - t1)) / (float)frames);
    float sum = 0.f;
    uint kept = 0;
    for (uint n = 0; n < npts; ++n) {
        const float r = resid[n];
        if (r < 0.f || r > thr) continue;
        const float w = tracks[((size_t)t2 * npts + n) * 4 + 3] * decay;
        sum += w * r;
        ++kept;
    }
    const float norm = kept > 0 ? 1.f / ((float)kept * (float)max(width, height)) : 0.f;
    out[0] = sum * norm;
    out[1] = (float)kept;
    out[2] = thr;
    out[3] = (float)valid;
}

// dL/d(extras planes 0, 1) at each kept query pixel (1/alpha times the sign), times `weight`, added to v_extras. One work-item, points
// in order: points that share a pixel add up (no lost updates) and the result is bitwise repeatable.
__kernel void flow_grad(const uint npts, const int width, const int height, const int t1, const int t2,
                        const int frames, const float weight,
                        __global const float* tracks,   // [T,N,4]
                        __global const float* extras,   // [C,H,W]
                        __global const float* alpha,    // [H,W]
                        __global const float* resid,    // [N]
                        __global const float* stats,    // [4] from flow_reduce
                        __global float* v_extras) {     // [C,H,W]
    if (get_global_id(0) != 0) return;
    const float kept = stats[1], thr = stats[2];
    if (kept <= 0.f) return;
    const float decay = exp(-2.f * fabs((float)(t2 - t1)) / (float)frames);
    const float norm = weight * decay * 0.5f / (kept * (float)max(width, height));
    for (uint n = 0; n < npts; ++n) {
        const float r = resid[n];
        if (r < 0.f || r > thr) continue;
        const float4 a = vload4((size_t)t1 * npts + n, tracks);
        const float4 b = vload4((size_t)t2 * npts + n, tracks);
        const int pix = (int)rint(a.y) * width + (int)rint(a.x);
        const float al = alpha[pix];
        const float g = b.w * norm / al;
        const float du = extras[pix] / al - b.x, dv = extras[width * height + pix] / al - b.y;
        v_extras[pix] += g * (du > 0.f ? 1.f : (du < 0.f ? -1.f : 0.f));
        v_extras[width * height + pix] += g * (dv > 0.f ? 1.f : (dv < 0.f ? -1.f : 0.f));
    }
}
