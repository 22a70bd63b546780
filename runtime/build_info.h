#pragma once
// What built this library: the project version, the git revision of the source tree ("-dirty"
// when it had uncommitted changes, "unknown" outside a git checkout), the compiler and the
// project's compile flags. Fixed when the library is built (cmake/build_info.cmake).
namespace dvr {

struct BuildInfo {
  const char* version;
  const char* revision;
  const char* compiler;
  const char* flags;
};

const BuildInfo& build_info();

}  // namespace dvr
