#pragma once
// The diffvla tool's command line, checked as a whole before any file is opened: which options each
// command takes, their values and their combinations (runtime/cli/diffvla.cpp uses it; so does the
// command-line fuzz target).
#include <string>
#include <vector>

#include "runtime/cli/args.h"
#include "runtime/planner.h"

namespace dvr {

// One option of a command: --name, the placeholder of its value (empty for a flag, which takes
// none) and its line of help.
struct OptionSpec {
  const char* name;
  const char* value;
  const char* help;
};

// A command: its name, the synopsis and summary of its usage and every option it accepts. The
// parser (parse_command) and the usage text (command_usage) are both made from this table.
struct CommandSpec {
  const char* name;
  const char* synopsis;
  const char* summary;
  std::vector<OptionSpec> options;
};

// The commands: inspect, plan, run, gen, cpu.
const std::vector<CommandSpec>& command_specs();
// The command named `name`, or nullptr.
const CommandSpec* find_command(const std::string& name);

// The usage of one command: its synopsis, summary and every option it accepts.
std::string command_usage(const CommandSpec& command);
// The usage of the tool: the commands, --help, help, --version and the exit status.
std::string tool_usage();

// Parses the options of `command` (command_specs()). Throws UsageError for an unknown command or
// an option the command does not accept.
Args parse_command(const std::string& command, const std::vector<std::string>& rest);

// plan / run: the session options (--budget, --include-weights, --threads, --profile, --level,
// --profiling). A budget must be a whole number of bytes above zero (omit it for none); --threads
// at most kMaxThreads.
SessionOptions session_options(const Args& a);
// run: the planner's options (--vla, --vla-every, --vla-threads, --staleness); the VLA threads must
// leave the cycle plan at least one of --threads (default: the usable cores).
PlannerOptions planner_options(const Args& a, const SessionOptions& so);
// --NAME as milliseconds in [0, kMaxOptionMs], or `def` when absent.
double option_ms(const Args& a, const std::string& name, double def);

constexpr int kMaxThreads = 1024;
constexpr double kMaxOptionMs = 24.0 * 3600.0 * 1000.0;  // a day

// The cores this process may run on (its affinity mask), at least 1.
int usable_cores();

// Parses and checks `argv` (the arguments after the program name: command, then its options) the
// way the tool does before it does any work. Throws UsageError; never touches the file system.
void check_command_line(const std::vector<std::string>& argv);

}  // namespace dvr
