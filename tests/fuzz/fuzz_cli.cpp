// libFuzzer target: the diffvla tool's command line. The input, split at NUL bytes, is argv after
// the program name; check_command_line must accept it or throw UsageError, nothing else.
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "runtime/cli/args.h"
#include "runtime/cli/options.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  std::vector<std::string> argv;
  const char* p = reinterpret_cast<const char*>(data);
  const char* end = p + size;
  while (p < end) {
    const char* nul = p;
    while (nul < end && *nul != '\0') ++nul;
    argv.emplace_back(p, nul);
    p = nul + 1;
  }
  try {
    dvr::check_command_line(argv);
  } catch (const dvr::UsageError&) {
  }
  return 0;
}
