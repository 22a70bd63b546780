// waypoint_pool, bev_waypoint_pool and traj_offset, AVX2 (8 lanes): instantiations of
// planning_simd.h over the shared traits.
#include "kernels/planning/planning_simd.h"
#include "kernels/simd/vec_avx2.h"

namespace dvr {

void waypoint_pool_avx2(const WaypointPoolArgs& a, ThreadSlice ts) {
  planning_simd::waypoint_pool<simd::Avx2>(a, ts);
}

void bev_waypoint_pool_avx2(const BevWaypointPoolArgs& a, ThreadSlice ts) {
  planning_simd::bev_waypoint_pool<simd::Avx2>(a, ts);
}

void traj_offset_avx2(const TrajOffsetArgs& a, ThreadSlice ts) {
  planning_simd::traj_offset<simd::Avx2>(a, ts);
}

}  // namespace dvr
