// waypoint_pool, bev_waypoint_pool and traj_offset, NEON (4 lanes): instantiations of
// planning_simd.h over the shared traits.
#include "kernels/planning/planning_simd.h"
#include "kernels/simd/vec_neon.h"

namespace dvr {

void waypoint_pool_neon(const WaypointPoolArgs& a, ThreadSlice ts) {
  planning_simd::waypoint_pool<simd::Neon>(a, ts);
}

void bev_waypoint_pool_neon(const BevWaypointPoolArgs& a, ThreadSlice ts) {
  planning_simd::bev_waypoint_pool<simd::Neon>(a, ts);
}

void traj_offset_neon(const TrajOffsetArgs& a, ThreadSlice ts) {
  planning_simd::traj_offset<simd::Neon>(a, ts);
}

}  // namespace dvr
