// Owns: quaternion -> rotation matrix and its vector-Jacobian product (quaternion (w,x,y,z), normalised).
// Matrices are row-major float[9].
#ifndef VGR_QUAT_H
#define VGR_QUAT_H

// The rotation of (w, x, y, z) into R[0..9), for scalars or lanes alike (splat/projection_lanes.h).
#define VGR_QUAT_TO_ROT(w, x, y, z, R)               \
    do {                                             \
        (R)[0] = 1.f - 2.f * ((y) * (y) + (z) * (z)); \
        (R)[1] = 2.f * ((x) * (y) - (w) * (z));       \
        (R)[2] = 2.f * ((x) * (z) + (w) * (y));       \
        (R)[3] = 2.f * ((x) * (y) + (w) * (z));       \
        (R)[4] = 1.f - 2.f * ((x) * (x) + (z) * (z)); \
        (R)[5] = 2.f * ((y) * (z) - (w) * (x));       \
        (R)[6] = 2.f * ((x) * (z) - (w) * (y));       \
        (R)[7] = 2.f * ((y) * (z) + (w) * (x));       \
        (R)[8] = 1.f - 2.f * ((x) * (x) + (y) * (y)); \
    } while (0)

inline void quat_to_rot(float w, float x, float y, float z, float* R) { VGR_QUAT_TO_ROT(w, x, y, z, R); }

// Given dL/dR (row-major), returns dL/d(w,x,y,z) of the normalised quaternion.
inline float4 quat_to_rot_vjp(float w, float x, float y, float z, const float* v_R) {
    float4 g;
    g.s0 = 2.f * (-z * v_R[1] + y * v_R[2] + z * v_R[3] - x * v_R[5] - y * v_R[6] + x * v_R[7]);
    g.s1 = 2.f * (y * v_R[1] + z * v_R[2] + y * v_R[3] - 2.f * x * v_R[4] - w * v_R[5] + z * v_R[6] + w * v_R[7] -
                  2.f * x * v_R[8]);
    g.s2 = 2.f * (-2.f * y * v_R[0] + x * v_R[1] + w * v_R[2] + x * v_R[3] + z * v_R[5] - w * v_R[6] + z * v_R[7] -
                  2.f * y * v_R[8]);
    g.s3 = 2.f * (-2.f * z * v_R[0] - w * v_R[1] + x * v_R[2] + w * v_R[3] - 2.f * z * v_R[4] + y * v_R[5] +
                  x * v_R[6] + y * v_R[7]);
    return g;
}

#endif
