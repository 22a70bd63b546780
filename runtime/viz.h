#pragma once
// The `diffvla run --viz` picture: the BEV with every candidate coloured by its ranking score and
// the chosen trajectory highlighted, beside the drivable-area camera's image with the drivable mask
// and the projected trajectories.
#include <string>

namespace dvr {

class Session;
struct Scene;
struct PlanningResult;

// Writes a PNG; throws dvr::Error when it cannot, or with kNoPicturesMessage in a build without
// OpenCV (DVR_WITH_OPENCV=OFF), which draws no pictures.
void write_visualization(const std::string& path, const Session& session, const Scene& scene,
                         const PlanningResult& result);

// Whether this build draws pictures (it has OpenCV).
bool pictures_available();
constexpr const char* kNoPicturesMessage = "this build has no OpenCV: pictures are not available";

}  // namespace dvr
