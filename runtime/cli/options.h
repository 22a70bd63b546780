#pragma once
// The diffvla tool's command line, checked as a whole before any file is opened: which options each
// command takes, their values and their combinations (runtime/cli/diffvla.cpp uses it; so does the
// command-line fuzz target).
#include <string>
#include <vector>

namespace dvr {

// Parses and checks `argv` (the arguments after the program name: command, then its options) the
// way the tool does before it does any work. Throws UsageError; never touches the file system.
void check_command_line(const std::vector<std::string>& argv);

}  // namespace dvr
