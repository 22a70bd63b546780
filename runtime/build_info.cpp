#include "runtime/build_info.h"

#include "dvr_build_info.h"

namespace dvr {

const BuildInfo& build_info() {
  static const BuildInfo info{DVR_BUILD_VERSION, DVR_BUILD_REVISION, DVR_BUILD_COMPILER,
                              DVR_BUILD_FLAGS};
  return info;
}

}  // namespace dvr
