#include "runtime/cli/args.h"

#include <cerrno>
#include <climits>
#include <cstdlib>

namespace dvr {

Args::Args(const std::vector<std::string>& argv, const std::set<std::string>& flags,
           const std::set<std::string>& options) {
  for (size_t i = 0; i < argv.size(); ++i) {
    const std::string& a = argv[i];
    if (a.rfind("--", 0) != 0 || a == "--") {
      positional_.push_back(a);
      continue;
    }
    std::string name = a.substr(2), value;
    const size_t eq = name.find('=');
    const bool inline_value = eq != std::string::npos;
    if (inline_value) {
      value = name.substr(eq + 1);
      name = name.substr(0, eq);
    }
    if (values_.count(name)) throw UsageError{"--" + name + " is given twice"};
    if (flags.count(name)) {
      if (inline_value) throw UsageError{"--" + name + " takes no value"};
      values_[name] = "1";
    } else if (options.count(name)) {
      if (!inline_value) {
        if (i + 1 >= argv.size()) throw UsageError{"--" + name + " needs a value"};
        value = argv[++i];
      }
      values_[name] = value;
    } else {
      throw UsageError{"unknown option --" + name};
    }
  }
}

bool Args::has(const std::string& name) const { return values_.count(name) != 0; }

std::string Args::get(const std::string& name, const std::string& def) const {
  auto it = values_.find(name);
  return it == values_.end() ? def : it->second;
}

int Args::get_int(const std::string& name, int def) const {
  if (!has(name)) return def;
  const std::string v = get(name);
  char* end = nullptr;
  errno = 0;
  const long x = std::strtol(v.c_str(), &end, 10);
  const size_t digit = !v.empty() && v[0] == '-' ? 1 : 0;  // no spaces or '+' before the digits
  if (v.size() <= digit || v[digit] < '0' || v[digit] > '9' || *end != '\0' || errno == ERANGE ||
      x < INT_MIN || x > INT_MAX)
    throw UsageError{"--" + name + " expects an integer, got '" + v + "'"};
  return static_cast<int>(x);
}

}  // namespace dvr
