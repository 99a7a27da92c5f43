#include "cli/dispatch.h"

#include <cstdio>
#include <string>

namespace covlm::cli {
namespace {

void print_to(FILE* out, std::string_view prefix, std::string_view header, std::span<const Subcommand> table) {
  if (!header.empty()) std::fprintf(out, "%.*s\n\n", static_cast<int>(header.size()), header.data());
  size_t width = 0;
  for (const auto& c : table) width = std::max(width, c.name.size());
  for (const auto& c : table)
    std::fprintf(out, "  %.*s %-*.*s  %.*s\n", static_cast<int>(prefix.size()), prefix.data(), static_cast<int>(width),
                 static_cast<int>(c.name.size()), c.name.data(), static_cast<int>(c.summary.size()),
                 c.summary.data());
  std::fprintf(out, "\n  %.*s <name> --help for its options\n", static_cast<int>(prefix.size()), prefix.data());
}

}  // namespace

void print_subcommands(std::string_view prefix, std::string_view header, std::span<const Subcommand> table) {
  print_to(stdout, prefix, header, table);
}

int dispatch(std::string_view prefix, std::string_view header, std::span<const Subcommand> table, int argc,
             char** argv, int (*fallback)(int, char**)) {
  const std::string_view first = argc >= 2 ? std::string_view(argv[1]) : std::string_view();
  for (const auto& c : table)
    if (c.name == first) return c.run(argc - 1, argv + 1);
  if (first == "--help" || first == "-h" || first == "help") {
    if (fallback) {
      // The fallback's own options come first; then the sub-commands.
      const int rc = fallback(argc, argv);
      std::printf("\n");
      print_to(stdout, prefix, "", table);
      return rc;
    }
    print_to(stdout, prefix, header, table);
    return 0;
  }
  if (fallback) return fallback(argc, argv);
  if (first.empty())
    std::fprintf(stderr, "%.*s: which one?\n\n", static_cast<int>(prefix.size()), prefix.data());
  else
    std::fprintf(stderr, "%.*s: unknown sub-command '%.*s'\n\n", static_cast<int>(prefix.size()), prefix.data(),
                 static_cast<int>(first.size()), first.data());
  print_to(stderr, prefix, header, table);
  return 2;
}

}  // namespace covlm::cli
