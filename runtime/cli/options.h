#pragma once
// The diffvla tool's command line, checked as a whole before any file is opened: which options each
// command takes, their values and their combinations (runtime/cli/diffvla.cpp uses it; so does the
// command-line fuzz target).
#include <string>
#include <vector>

#include "runtime/cli/args.h"
#include "runtime/planner.h"

namespace dvr {

// The commands: inspect, plan, run, gen, cpu. Throws UsageError for any other.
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
