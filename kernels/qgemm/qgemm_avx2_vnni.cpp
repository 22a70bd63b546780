// AVX-VNNI (256-bit vpdpbusd) qgemm for q8_0 and q4_0 weights. Tiles:
// kernels/qgemm/qgemm_avx2_tiles.h.
#include "kernels/qgemm/qgemm.h"
#include "kernels/qgemm/qgemm_avx2_tiles.h"
#include "kernels/qgemm/qgemm_tiles.h"

namespace dvr {

void qgemm_q8_0_avx2_vnni(const QGemmArgs& a, ThreadSlice ts) {
  qgemm_detail::run_tiles<qgemm_detail::Avx2Tiles<QWeightType::q8_0, true>>(a, ts);
}

void qgemm_q4_0_avx2_vnni(const QGemmArgs& a, ThreadSlice ts) {
  qgemm_detail::run_tiles<qgemm_detail::Avx2Tiles<QWeightType::q4_0, true>>(a, ts);
}

}  // namespace dvr
