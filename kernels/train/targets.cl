// Owns: the step's targets from their compact device form (src/train/targets.cpp): 8-bit frames to floats,
// object ids to one-hot label planes, 16-bit feature maps at their own size to the working size (bilinear,
// pixel centres aligned, edges clamped). The loss kernels then read float planes [K,H,W] as before.

__kernel void unpack_rgb8(const uint n,                 // 3 H W
                          __global const uchar* src,    // [3,H,W]
                          __global float* dst) {        // [3,H,W]
    const uint i = get_global_id(0);
    if (i >= n) return;
    dst[i] = (float)src[i] / 255.f;
}

__kernel void unpack_labels(const uint hw, const int objects,
                            __global const uchar* ids,  // [H,W] 0 background, k object k
                            __global float* dst) {      // [objects,H,W] one-hot
    const uint p = get_global_id(0);
    if (p >= hw) return;
    const int id = ids[p];
    for (int k = 0; k < objects; ++k) dst[(size_t)k * hw + p] = id == k + 1 ? 1.f : 0.f;
}

__kernel void sample_features(const int width, const int height, const int fw, const int fh, const int D,
                              __global const half* src,  // [D,fh,fw]
                              __global float* dst) {     // [D,H,W]
    const int x = get_global_id(0), y = get_global_id(1);
    if (x >= width || y >= height) return;
    const float sx = clamp(((float)x + 0.5f) * (float)fw / (float)width - 0.5f, 0.f, (float)(fw - 1));
    const float sy = clamp(((float)y + 0.5f) * (float)fh / (float)height - 0.5f, 0.f, (float)(fh - 1));
    const int x0 = (int)sx, y0 = (int)sy;
    const int x1 = min(x0 + 1, fw - 1), y1 = min(y0 + 1, fh - 1);
    const float ax = sx - (float)x0, ay = sy - (float)y0;
    const size_t fhw = (size_t)fw * fh, hw = (size_t)width * height;
    for (int d = 0; d < D; ++d) {
        const size_t b = (size_t)d * fhw;
        const float v00 = vload_half(b + (size_t)y0 * fw + x0, src), v01 = vload_half(b + (size_t)y0 * fw + x1, src);
        const float v10 = vload_half(b + (size_t)y1 * fw + x0, src), v11 = vload_half(b + (size_t)y1 * fw + x1, src);
        dst[(size_t)d * hw + (size_t)y * width + x] =
            (1.f - ay) * ((1.f - ax) * v00 + ax * v01) + ay * ((1.f - ax) * v10 + ax * v11);
    }
}
