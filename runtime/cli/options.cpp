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

// The session options of plan and run.
const std::vector<OptionSpec> kSessionOptions = {
    {"budget", "SIZE", "memory budget (e.g. 64M, 1.5G); compilation fails if the plan needs more"},
    {"include-weights", "", "count the memory-mapped weights against the budget"},
    {"threads", "N", "worker threads (default: the cores this process may run on)"},
    {"cpus", "LIST", "pin thread t to the t-th CPU of LIST (e.g. 0-3,6; thread 0: the caller)"},
    {"spin-us", "N", "how long a waiting thread spins before it sleeps (default 50)"},
    {"priority", "N", "run the threads SCHED_FIFO at priority N (1-99; needs CAP_SYS_NICE)"},
    {"engine", "E", "pool (default) or openmp (the former engine: a barrier per node)"},
    {"lock-memory", "", "mlock the weights, constants and arena (needs RLIMIT_MEMLOCK or CAP_IPC_LOCK)"},
    {"no-prefault", "", "do not read every page of the weights at compile"},
    {"no-huge-pages", "", "do not ask for transparent huge pages for the arena"},
    {"no-warm-up", "", "no warm-up cycle at the end of compile"},
    {"profile", "P", "exact (default, bit-reproducible) or fast"},
    {"level", "L", "force an ISA level (scalar, avx2, ...; default: the best supported)"},
    {"profiling", "", "time every node"},
    {"no-verify", "", "skip the tensor checksums (and the finiteness scan of the weights)"},
};

std::vector<OptionSpec> with_session_options(std::vector<OptionSpec> own) {
  own.insert(own.end(), kSessionOptions.begin(), kSessionOptions.end());
  return own;
}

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

const std::vector<CommandSpec>& command_specs() {
  static const std::vector<CommandSpec> specs = {
      {"inspect", "inspect FILE [--no-verify]", "metadata, tensors, sizes and checksum status of a model file",
       {{"no-verify", "", "list the tensors without verifying their checksums and values"}}},
      {"plan", "plan FILE [options]", "compile the plan and print it (per node and totals)",
       with_session_options({{"json", "", "print the plan as JSON instead of a table"}})},
      {"run", "run --model FILE [options]", "compile, run and print results and timings",
       with_session_options({
           {"model", "FILE", "the model file (a DiffVLA++ model or a synthetic one from gen)"},
           {"scene", "DIR", "the scene to plan from (DiffVLA++ models; docs/SCENE_FORMAT.md)"},
           {"scene-mask", "", "use the scene's drivable mask"},
           {"repeat", "N", "runs to time after a warm-up (default 5)"},
           {"json", "OUT", "write the result as JSON"},
           {"samples", "OUT.csv", "write every timed cycle's total and per-stage times (ms)"},
           {"viz", "OUT.png", "BEV with the candidates and the camera view with the trajectory"},
           {"vla", "MODE", "VLA branch: every (default when the file has it), async or off"},
           {"vla-every", "N", "async: start a VLA pass at most every N cycles (default 4)"},
           {"vla-threads", "N", "async: threads of the VLA pass (default half of --threads)"},
           {"staleness", "MS", "async: ignore VLA results older than MS (default 2000)"},
           {"cycle-ms", "MS", "async: pace the --repeat cycles MS apart (default 100)"},
           {"deadline-ms", "MS", "a per-cycle deadline: overruns are reported (stage, node, ms)"},
           {"stop-at-deadline", "", "stop a cycle at its deadline: it fails (exit 3), no plan"},
       })},
      {"gen", "gen --config NAME --out FILE", "write a synthetic model file (--seed N; --list shows configs)",
       {{"config", "NAME", "the configuration (see --list)"},
        {"out", "FILE", "the model file to write"},
        {"seed", "N", "the seed of the weights (default 1)"},
        {"list", "", "list the configurations"}}},
      {"cpu", "cpu", "CPU features and the ISA levels this machine can run", {}},
  };
  return specs;
}

const CommandSpec* find_command(const std::string& name) {
  for (const CommandSpec& c : command_specs())
    if (name == c.name) return &c;
  return nullptr;
}

namespace {

const char* kExitStatus =
    "Each option may be given once, as --name VALUE or --name=VALUE. Exit status: 0 a plan, 1 an error,\n"
    "2 a malformed command line, 3 a cycle that failed the output contract (no plan: the status and\n"
    "reason are printed).\n";

}  // namespace

std::string command_usage(const CommandSpec& c) {
  std::string out = std::string("usage: diffvla ") + c.synopsis + "\n  " + c.summary + "\n";
  if (!c.options.empty()) out += "\noptions:\n";
  for (const OptionSpec& o : c.options) {
    std::string left = std::string("  --") + o.name + (*o.value ? std::string(" ") + o.value : "");
    if (left.size() < 24) left.resize(24, ' ');
    else left += "  ";
    out += left + o.help + "\n";
  }
  return out + "\n" + kExitStatus;
}

std::string tool_usage() {
  std::string out = "usage: diffvla <command> [options]\n\ncommands:\n";
  auto line = [&](const std::string& left, const std::string& help) {
    std::string l = "  " + left;
    if (l.size() < 36) l.resize(36, ' ');
    else l += "  ";
    out += l + help + "\n";
  };
  for (const CommandSpec& c : command_specs()) line(c.synopsis, c.summary);
  line("help [COMMAND]", "this text, or the usage of COMMAND");
  line("--version", "version, git revision, compiler, flags, ISA levels compiled in");
  out += "\n`diffvla <command> --help` (or -h) lists every option of the command.\n";
  return out + kExitStatus;
}

Args parse_command(const std::string& cmd, const std::vector<std::string>& rest) {
  const CommandSpec* c = find_command(cmd);
  if (!c) throw UsageError{"unknown command '" + cmd + "'"};
  std::set<std::string> flags, options;
  for (const OptionSpec& o : c->options) (*o.value ? options : flags).insert(o.name);
  return Args(rest, flags, options);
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
