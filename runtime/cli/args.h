#pragma once
// Command-line parsing for the diffvla tool: "--name value", "--name=value" and flags.
#include <map>
#include <set>
#include <string>
#include <vector>

namespace dvr {

class Args {
 public:
  // `flags` take no value; `options` take one. Anything else starting with "--" is an error.
  Args(const std::vector<std::string>& argv, const std::set<std::string>& flags,
       const std::set<std::string>& options);
  bool has(const std::string& name) const;
  std::string get(const std::string& name, const std::string& def = "") const;
  int get_int(const std::string& name, int def) const;
  const std::vector<std::string>& positional() const { return positional_; }

 private:
  std::map<std::string, std::string> values_;
  std::vector<std::string> positional_;
};

// Thrown for a malformed command line; main prints it with the command's usage (exit code 2).
struct UsageError {
  std::string message;
};

}  // namespace dvr
