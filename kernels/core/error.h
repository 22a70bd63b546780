#pragma once
// The project's one error type. Messages name the problem and, where it helps, what was expected.
#include <stdexcept>
#include <string>

namespace dvr {

class Error : public std::runtime_error {
 public:
  explicit Error(const std::string& what) : std::runtime_error(what) {}
};

}  // namespace dvr
