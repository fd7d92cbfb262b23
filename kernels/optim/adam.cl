// Owns: one Adam step over a parameter array, in place: the moments m, v are updated from the gradient g
// and p -= lr * (m / bc1) / (sqrt(v / bc2) + eps), with the bias corrections bc1 = 1 - b1^t, bc2 = 1 - b2^t
// computed by the host in double. One work-item per value; global round_up(n, local).
__kernel void adam_step(const uint n, const float lr, const float b1, const float b2, const float eps,
                        const float bc1, const float bc2,
                        __global float* p,        // [n]
                        __global const float* g,  // [n]
                        __global float* m,        // [n]
                        __global float* v) {      // [n]
    const uint i = get_global_id(0);
    if (i >= n) return;
    const float gi = g[i];
    const float mi = b1 * m[i] + (1.0f - b1) * gi;
    const float vi = b2 * v[i] + (1.0f - b2) * gi * gi;
    m[i] = mi;
    v[i] = vi;
    p[i] -= lr * (mi / bc1) / (sqrt(vi / bc2) + eps);
}
