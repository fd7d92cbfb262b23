// Owns: the bridge to CLBlast. CLBlast runs on the Runtime's own context and queue; its errors become
// vgr::ClError naming the routine. Row-major layout throughout.
#pragma once

#include "host/runtime.hpp"

namespace vgr::blas {

// C[m,n] = alpha * op(A) * op(B) + beta * C, row-major, with leading dimensions lda, ldb, ldc.
void gemm(Runtime& rt, bool trans_a, bool trans_b, size_t m, size_t n, size_t k, float alpha,
          const Buffer<float>& a, size_t lda, const Buffer<float>& b, size_t ldb, float beta, Buffer<float>& c,
          size_t ldc);

}  // namespace vgr::blas
