// Owns: what the per-Gaussian mask and layer terms (gauss_mask.cl, gauss_layer.cl) read alike: the object a
// Gaussian is labelled as, and the distance from that object's mask at its centre, bilinear in the
// distance field [K,T,H,W] (1/32 px; MASK_OTHER and above: another object's mask or k not seen).
#ifndef VGR_MASK_FIELD_H
#define VGR_MASK_FIELD_H

#define MASK_OTHER 65534  // this value and above: not counted
#define MASK_SCALE 32.f

// The object (0-based label channel) whose label is largest, if it is above 0.5; -1 otherwise.
inline int labelled_object(const uint i, const int objects, const int attr_width, __global const float* attrs) {
    int k = 0;
    float best = attrs[(size_t)i * attr_width];
    for (int j = 1; j < objects; ++j) {
        const float a = attrs[(size_t)i * attr_width + j];
        if (a > best) best = a, k = j;
    }
    return best > 0.5f ? k : -1;
}

// The distance d (px) from object k's mask at frame t at pixel (u, v), and its derivatives in u and v
// (grad). False when (u, v) lies outside the pixel centres or any of the four field values around it is
// MASK_OTHER or above (another object's mask, or k not seen at t).
inline bool mask_distance(const float u, const float v, const int k, const int t, const int frames, const int width,
                          const int height, __global const ushort* dist, float* d, float2* grad) {
    if (!(u >= 0.f && v >= 0.f && u <= (float)(width - 1) && v <= (float)(height - 1))) return false;
    const int x0 = min((int)u, max(width - 2, 0)), y0 = min((int)v, max(height - 2, 0));
    const int x1 = min(x0 + 1, width - 1), y1 = min(y0 + 1, height - 1);
    const float ax = u - (float)x0, ay = v - (float)y0;
    const size_t base = ((size_t)k * frames + t) * (size_t)height * width;
    const uint q00 = dist[base + (size_t)y0 * width + x0], q01 = dist[base + (size_t)y0 * width + x1];
    const uint q10 = dist[base + (size_t)y1 * width + x0], q11 = dist[base + (size_t)y1 * width + x1];
    if (q00 >= MASK_OTHER || q01 >= MASK_OTHER || q10 >= MASK_OTHER || q11 >= MASK_OTHER) return false;
    const float d00 = (float)q00 / MASK_SCALE, d01 = (float)q01 / MASK_SCALE;
    const float d10 = (float)q10 / MASK_SCALE, d11 = (float)q11 / MASK_SCALE;
    *d = (1.f - ay) * ((1.f - ax) * d00 + ax * d01) + ay * ((1.f - ax) * d10 + ax * d11);
    *grad = (float2)((1.f - ay) * (d01 - d00) + ay * (d11 - d10), (1.f - ax) * (d10 - d00) + ax * (d11 - d01));
    return true;
}

#endif
