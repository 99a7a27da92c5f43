// One dispatcher for `covlm <command>` and for the commands with sub-commands (eval, review,
// audit): a table of names, functions and summaries, the same help text layout and the same exit
// codes everywhere (0 for --help, 2 for a missing or unknown name).
#pragma once

#include <span>
#include <string_view>

namespace covlm::cli {

struct Subcommand {
  std::string_view name;
  int (*run)(int argc, char** argv);  // argv[0] is the sub-command's name
  std::string_view summary;
};

// The usage text of a table: `prefix` ("covlm eval") and `header` lines first, then one line
// per entry.
void print_subcommands(std::string_view prefix, std::string_view header, std::span<const Subcommand> table);

// Runs the entry argv[1] names. Without a name, or with one no entry has: `fallback` when
// given (it gets argc, argv unchanged), else the usage text on stderr and exit 2. --help and -h
// print the usage text on stdout and exit 0.
int dispatch(std::string_view prefix, std::string_view header, std::span<const Subcommand> table, int argc,
             char** argv, int (*fallback)(int, char**) = nullptr);

}  // namespace covlm::cli
