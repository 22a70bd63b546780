#include "runtime/cli/options.h"

#include <algorithm>
#include <cctype>
#include <cmath>

#include "graph/plan.h"
#include "kernels/core/cpu_features.h"
#include "kernels/core/error.h"
#include "runtime/worker_pool.h"

namespace dvr {

namespace {

const std::set<std::string> kPlanFlags = {"include-weights", "profiling", "json", "no-verify",
                                          "lock-memory", "no-prefault", "no-huge-pages", "no-warm-up"};
const std::set<std::string> kPlanOptions = {"budget", "threads", "profile", "level", "cpus", "spin-us", "priority",
                                            "engine"};

// A decimal number (digits, optionally a point and more digits) then an optional unit: B, K/KB/KiB,
// M/MB/MiB, G/GB/GiB (all binary). Refuses signs, hex, exponents and spaces.
bool parse_budget(const std::string& text, uint64_t* out) {
  size_t i = 0;
  while (i < text.size() && std::isdigit(static_cast<unsigned char>(text[i]))) ++i;
  if (i == 0) return false;
  if (i < text.size() && text[i] == '.') {
    const size_t frac = ++i;
    while (i < text.size() && std::isdigit(static_cast<unsigned char>(text[i]))) ++i;
    if (i == frac) return false;
  }
  if (i > 24) return false;
  for (size_t j = i; j < text.size(); ++j)  // the unit: letters only (parse_bytes checks which)
    if (!std::isalpha(static_cast<unsigned char>(text[j]))) return false;
  return parse_bytes(text, out);
}

}  // namespace

Args parse_command(const std::string& cmd, const std::vector<std::string>& rest) {
  if (cmd == "inspect") return Args(rest, {"no-verify"}, {});
  if (cmd == "plan") return Args(rest, kPlanFlags, kPlanOptions);
  if (cmd == "run") {
    std::set<std::string> options = kPlanOptions;
    options.insert({"model", "repeat", "json", "scene", "viz", "vla", "vla-every", "vla-threads",
                    "staleness", "cycle-ms", "samples", "deadline-ms"});
    std::set<std::string> flags = kPlanFlags;
    flags.erase("json");  // run --json takes a file
    flags.insert("scene-mask");
    flags.insert("stop-at-deadline");
    return Args(rest, flags, options);
  }
  if (cmd == "gen") return Args(rest, {"list"}, {"config", "out", "seed"});
  if (cmd == "cpu") return Args(rest, {}, {});
  throw UsageError{"unknown command '" + cmd + "'"};
}

int usable_cores() { return std::max<int>(1, static_cast<int>(usable_cpus().size())); }

SessionOptions session_options(const Args& a) {
  SessionOptions o;
  if (a.has("budget")) {
    const std::string& b = a.get("budget");
    if (!parse_budget(b, &o.budget_bytes))
      throw UsageError{"--budget expects a size such as 512M or 2G, got '" + b + "'"};
    if (o.budget_bytes == 0)
      throw UsageError{"--budget " + b + " is less than one byte (omit --budget for no limit)"};
  }
  o.budget_includes_weights = a.has("include-weights");
  o.threads = a.get_int("threads", 0);
  if (a.has("threads") && (o.threads < 1 || o.threads > kMaxThreads))
    throw UsageError{"--threads must be 1 to " + std::to_string(kMaxThreads)};
  if (a.has("profile") && !parse_profile(a.get("profile"), &o.profile))
    throw UsageError{"--profile must be exact or fast, got '" + a.get("profile") + "'"};
  if (a.has("level")) {
    Level l;
    if (!parse_level(a.get("level"), &l))
      throw UsageError{"unknown --level '" + a.get("level") + "' (levels: " + host_level_names() + ")"};
    o.level = l;
  }
  o.profiling = a.has("profiling");
  o.lock_memory = a.has("lock-memory");
  o.prefault = !a.has("no-prefault");
  o.huge_pages = !a.has("no-huge-pages");
  o.warm_up = !a.has("no-warm-up");
  if (a.has("cpus")) {
    try {
      o.cpus = parse_cpu_list(a.get("cpus"));
    } catch (const Error& e) {
      throw UsageError{std::string("--cpus: ") + e.what()};
    }
  }
  if (a.has("engine")) {
    const std::string e = a.get("engine");
    if (e == "pool")
      o.engine = Engine::pool;
    else if (e == "openmp")
      o.engine = Engine::openmp;
    else
      throw UsageError{"--engine must be pool or openmp, got '" + e + "'"};
    if (o.engine == Engine::openmp && (a.has("cpus") || a.has("priority") || a.has("spin-us")))
      throw UsageError{"--engine openmp takes no --cpus, --priority or --spin-us"};
  }
  o.spin_us = a.get_int("spin-us", o.spin_us);
  if (o.spin_us < 0 || o.spin_us > 1000000) throw UsageError{"--spin-us must be 0 to 1000000"};
  o.fifo_priority = a.get_int("priority", 0);
  if (a.has("priority") && (o.fifo_priority < 1 || o.fifo_priority > 99))
    throw UsageError{"--priority must be a SCHED_FIFO priority from 1 to 99"};
  return o;
}

double option_ms(const Args& a, const std::string& name, double def) {
  if (!a.has(name)) return def;
  const std::string& text = a.get(name);
  char* end = nullptr;
  const double v = std::strtod(text.c_str(), &end);
  if (text.empty() || end == text.c_str() || *end || !std::isdigit(static_cast<unsigned char>(text[0])) ||
      !(v >= 0 && v <= kMaxOptionMs))
    throw UsageError{"--" + name + " expects milliseconds from 0 to " + std::to_string(static_cast<int64_t>(kMaxOptionMs)) +
                     ", got '" + text + "'"};
  return v;
}

PlannerOptions planner_options(const Args& a, const SessionOptions& so) {
  PlannerOptions po;
  po.session = so;
  if (a.has("vla")) {
    const std::string v = a.get("vla");
    if (v == "every")
      po.vla = VlaRate::every_cycle;
    else if (v == "async")
      po.vla = VlaRate::asynchronous;
    else if (v == "off")
      po.vla = VlaRate::off;
    else
      throw UsageError{"--vla must be every, async or off, got '" + v + "'"};
  }
  po.vla_every = a.get_int("vla-every", po.vla_every);
  if (po.vla_every < 1) throw UsageError{"--vla-every must be at least 1"};
  po.vla_threads = a.get_int("vla-threads", 0);
  if (a.has("vla-threads")) {
    const int total = default_threads(so);
    if (po.vla_threads < 1 || po.vla_threads >= total)
      throw UsageError{"--vla-threads must be 1 to " + std::to_string(total - 1) +
                       ": the cycle plan needs at least one of the " + std::to_string(total) +
                       " threads" + (so.threads > 0 ? " of --threads" : so.cpus.empty() ? " (the usable cores)" : " (one per CPU of --cpus)")};
  }
  po.staleness_ms = option_ms(a, "staleness", po.staleness_ms);
  po.deadline_ms = option_ms(a, "deadline-ms", 0);
  if (a.has("deadline-ms") && !(po.deadline_ms > 0)) throw UsageError{"--deadline-ms must be more than 0"};
  po.stop_at_deadline = a.has("stop-at-deadline");
  if (po.stop_at_deadline && !a.has("deadline-ms")) throw UsageError{"--stop-at-deadline needs --deadline-ms"};
  option_ms(a, "cycle-ms", 100);
  const bool async_only = a.has("vla-every") || a.has("vla-threads") || a.has("staleness") || a.has("cycle-ms");
  if (async_only && po.vla != VlaRate::asynchronous)
    throw UsageError{"--vla-every, --vla-threads, --staleness and --cycle-ms need --vla async"};
  return po;
}

void check_command_line(const std::vector<std::string>& argv) {
  if (argv.empty()) throw UsageError{"no command"};
  const std::string& cmd = argv[0];
  const Args a = parse_command(cmd, std::vector<std::string>(argv.begin() + 1, argv.end()));
  if (cmd == "inspect" && a.positional().size() != 1) throw UsageError{"inspect takes one model file"};
  if (cmd == "plan") {
    if (a.positional().size() != 1) throw UsageError{"plan takes one model file"};
    session_options(a);
  }
  if (cmd == "run") {
    if (!a.has("model")) throw UsageError{"run needs --model FILE"};
    if (!a.positional().empty()) throw UsageError{"run takes no positional argument ('" + a.positional()[0] + "')"};
    if (a.get_int("repeat", 5) < 1) throw UsageError{"--repeat must be at least 1"};
    for (const char* path : {"model", "scene", "json", "viz"})
      if (a.has(path) && a.get(path).empty()) throw UsageError{std::string("--") + path + " needs a non-empty path"};
    if (a.has("viz")) {
      const std::string& v = a.get("viz");
      const size_t dot = v.rfind('.');
      std::string ext = dot == std::string::npos ? "" : v.substr(dot);
      for (char& c : ext) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
      if (ext != ".png" && ext != ".jpg" && ext != ".jpeg")
        throw UsageError{"--viz writes a picture: the file name must end in .png, .jpg or .jpeg, got '" + v + "'"};
    }
    planner_options(a, session_options(a));
  }
  if (cmd == "gen") {
    if (!a.has("list") && (!a.has("config") || !a.has("out")))
      throw UsageError{"gen needs --config NAME and --out FILE"};
    if (a.get_int("seed", 1) < 0) throw UsageError{"--seed must be at least 0"};
  }
  if ((cmd == "gen" || cmd == "cpu") && !a.positional().empty())
    throw UsageError{cmd + " takes no positional argument ('" + a.positional()[0] + "')"};
}

}  // namespace dvr
