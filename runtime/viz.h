#pragma once
// The `diffvla run --viz` picture: the BEV with every candidate coloured by its ranking score and
// the chosen trajectory highlighted, beside the drivable-area camera's image with the drivable mask
// and the projected trajectories.
#include <string>

namespace dvr {

class Session;
struct Scene;
struct PlanningResult;

// Writes a PNG; throws dvr::Error when it cannot.
void write_visualization(const std::string& path, const Session& session, const Scene& scene,
                         const PlanningResult& result);

}  // namespace dvr
