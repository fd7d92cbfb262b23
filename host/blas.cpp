// Owns: CLBlast calls on the Runtime's queue, with shape checks before the call.
#include "host/blas.hpp"

#include <clblast.h>

#include <string>

namespace vgr::blas {

void gemm(Runtime& rt, bool trans_a, bool trans_b, size_t m, size_t n, size_t k, float alpha,
          const Buffer<float>& a, size_t lda, const Buffer<float>& b, size_t ldb, float beta, Buffer<float>& c,
          size_t ldc) {
    const size_t a_rows = trans_a ? k : m, a_cols = trans_a ? m : k;
    const size_t b_rows = trans_b ? n : k, b_cols = trans_b ? k : n;
    auto need = [&](const std::string& nm, size_t have, size_t rows, size_t cols, size_t ld) {
        if (ld < cols || (rows > 0 && have < (rows - 1) * ld + cols))
            throw LaunchError("gemm: buffer '" + nm + "' of " + std::to_string(have) + " elements is too small for " +
                              std::to_string(rows) + "x" + std::to_string(cols) + " with leading dimension " +
                              std::to_string(ld));
    };
    need(a.name(), a.size(), a_rows, a_cols, lda);
    need(b.name(), b.size(), b_rows, b_cols, ldb);
    need(c.name(), c.size(), m, n, ldc);
    cl_command_queue q = rt.queue();
    auto status = clblast::Gemm<float>(clblast::Layout::kRowMajor,
                                       trans_a ? clblast::Transpose::kYes : clblast::Transpose::kNo,
                                       trans_b ? clblast::Transpose::kYes : clblast::Transpose::kNo, m, n, k, alpha,
                                       a.mem(), 0, lda, b.mem(), 0, ldb, beta, c.mem(), 0, ldc, &q, nullptr);
    if (status != clblast::StatusCode::kSuccess)
        throw ClError("clblast::Gemm(" + std::to_string(m) + "x" + std::to_string(n) + "x" + std::to_string(k) + ")",
                      static_cast<int>(status), rt.device().label());
    if (rt.options().sync_each_launch) rt.finish();
}

}  // namespace vgr::blas
