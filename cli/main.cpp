// covlm: one binary, one subcommand per job (see README "Commands").
#include <CLI/CLI.hpp>

#include <cstdio>
#include <cstring>
#include <exception>
#include <string_view>

#include "builder/rules.h"
#include "cli/commands.h"
#include "cli/dispatch.h"
#include "covlm/version.h"

namespace {

constexpr int kUsageError = 2;
// CLI::ExitCodes: IncorrectConstruction (100) up to BaseClass (127).
constexpr int kCli11FirstCode = 100, kCli11LastCode = 127;

constexpr covlm::cli::Subcommand kCommands[] = {
    {"synth", covlm::cli::RunSynth, "write a synthetic V2X-Seq-SPD tree (with ground truth beside it)"},
    {"inspect", covlm::cli::RunInspect, "read a V2X-Seq-SPD tree; print its summary and every problem"},
    {"build", covlm::cli::RunBuild, "fill the work database: rule layers, then drafts (HTTP or offline) and checks"},
    {"stats", covlm::cli::RunStats, "print the benchmark figures of a work database"},
    {"export", covlm::cli::RunExport, "write the benchmark release (or only its L1 files) from a work database"},
    {"review", covlm::cli::RunReview, "the human review: window, sheets, mark, import, status, merge, ..."},
    {"audit", covlm::cli::RunAudit, "the two-reviewer audit: sample, adjudicate, report"},
    {"eval", covlm::cli::RunEval, "score CDQA or CP predictions against a release"},
    {"drafts", covlm::cli::RunDrafts, "drafting through batch files: export-batch, import-batch (vLLM run-batch, batch APIs)"},
};

}  // namespace

int main(int argc, char** argv) {
  const std::string_view first = argc >= 2 ? std::string_view(argv[1]) : std::string_view();
  if (first == "--version" || first == "-V") {
    std::printf("covlm %s\n", covlm::kToolkitVersion);
    return 0;
  }
  const std::string header = std::string("covlm ") + covlm::kToolkitVersion +
                             ": builds and reviews the CoVLM-Bench cooperative-driving benchmark\n\n"
                             "usage: covlm <command> [options]   (covlm --version: the toolkit version)";
  try {
    // Every usage error exits 2: CLI11's own exit codes (100 and up, from CLI11_PARSE) and
    // the CLI::ValidationError a command throws after parsing are mapped here, in one place.
    const int rc = covlm::cli::dispatch("covlm", header, kCommands, argc, argv);
    return rc >= kCli11FirstCode && rc <= kCli11LastCode ? kUsageError : rc;
  } catch (const CLI::Error& e) {
    std::fprintf(stderr, "covlm %s: usage error: %s\n", argv[1], e.what());
    return kUsageError;
  } catch (const covlm::RulesError& e) {  // a bad rules file is a usage error, found before anything is written
    std::fprintf(stderr, "covlm %s: usage error: %s\n", argv[1], e.what());
    return kUsageError;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "covlm %s: error: %s\n", argv[1], e.what());
    return 1;
  }
}
