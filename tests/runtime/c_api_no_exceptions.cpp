// The C++ wrapper in its status-code form (compiled with -fno-exceptions for test_c_api, which
// links it beside the throwing form: the two live in distinct inline namespaces).
#include <diffvla/diffvla.hpp>

#ifdef __cpp_exceptions
#error "this file must be compiled with -fno-exceptions"
#endif

namespace dvr::test {

dvr_status wrapper_open_status(const char* path) {
  api::Planner p;
  const dvr_status s = p.open(path);
  if (s != DVR_OK) return s;
  dvr_options o = api::default_options();
  o.threads = 1;
  o.vla_rate = DVR_VLA_OFF;
  return p.compile(o);
}

}  // namespace dvr::test
