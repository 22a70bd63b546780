#include "runtime/cli/options.h"

#include "runtime/cli/args.h"

namespace dvr {

void check_command_line(const std::vector<std::string>& argv) {
  if (argv.empty()) throw UsageError{"no command"};
  const std::string& cmd = argv[0];
  const std::vector<std::string> rest(argv.begin() + 1, argv.end());
  const std::set<std::string> plan_flags = {"include-weights", "profiling", "json", "no-verify"};
  const std::set<std::string> plan_options = {"budget", "threads", "profile", "level"};
  if (cmd == "inspect") {
    Args a(rest, {"no-verify"}, {});
  } else if (cmd == "plan") {
    Args a(rest, plan_flags, plan_options);
    a.get_int("threads", 0);
  } else if (cmd == "run") {
    std::set<std::string> options = plan_options;
    options.insert({"model", "repeat", "json", "scene", "viz", "vla", "vla-every", "vla-threads",
                    "staleness", "cycle-ms"});
    std::set<std::string> flags = {"include-weights", "profiling", "no-verify", "scene-mask"};
    Args a(rest, flags, options);
    a.get_int("threads", 0);
    a.get_int("repeat", 5);
    a.get_int("vla-every", 4);
    a.get_int("vla-threads", 0);
  } else if (cmd == "gen") {
    Args a(rest, {"list"}, {"config", "out", "seed"});
    a.get_int("seed", 1);
  } else if (cmd == "cpu") {
    Args a(rest, {}, {});
  } else {
    throw UsageError{"unknown command '" + cmd + "'"};
  }
}

}  // namespace dvr
