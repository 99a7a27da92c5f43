// `covlm eval cdqa|cp`: score predictions against a release the way the paper does (Section 5,
// Appendix C); the scoring rules are in eval/ and docs/evaluation.md. `covlm eval baselines`:
// the text-only baselines of a release's CDQA prompts (eval/cdqa_baselines.h).
#include <CLI/CLI.hpp>

#include <cstdio>
#include <fstream>

#include "cli/commands.h"
#include "cli/dispatch.h"
#include "eval/answer_normalize.h"
#include "eval/cdqa_baselines.h"
#include "eval/cdqa_eval.h"
#include "eval/cp_eval.h"

namespace covlm::cli {
namespace {

void write_or_print(const std::string& out, const std::string& text) {
  if (out.empty() || out == "-") {
    std::fwrite(text.data(), 1, text.size(), stdout);
    return;
  }
  const std::string tmp = out + ".partial";
  {
    std::ofstream f(tmp, std::ios::binary);
    f << text;
    if (!f) throw std::runtime_error(out + ": cannot write");
  }
  std::filesystem::rename(tmp, out);
}

template <typename Report, typename Opts, typename Refs, typename Eval, typename Md>
int run_eval(int argc, char** argv, const char* name, const char* summary, Refs refs_in, Eval eval, Md md) {
  CLI::App app{summary, std::string("covlm eval ") + name};
  std::string release, pred, out, format = "md";
  Opts o;
  app.add_option("--release", release, "release folder")->required()->check(CLI::ExistingDirectory);
  app.add_option("--pred", pred, "predictions (JSONL)")->required()->check(CLI::ExistingFile);
  app.add_option("--split", o.split, "split to score (\"\" for all)")->capture_default_str();
  app.add_option("--format", format, "md or json")->check(CLI::IsMember({"md", "json"}));
  app.add_option("--out", out, "write the report here (default: stdout)");
  CLI11_PARSE(app, argc, argv);
  try {
    const Report r = eval(refs_in(std::filesystem::path(release)), pred, o);
    write_or_print(out, format == "json" ? eval::to_json(r).dump(2) + "\n" : md(r));
  } catch (const eval::InputError& e) {
    std::fprintf(stderr, "covlm eval %s: %zu problem(s) in the input:\n", name, e.problems.size());
    for (size_t i = 0; i < e.problems.size() && i < 50; ++i)
      std::fprintf(stderr, "  %s\n", eval::describe(e.problems[i]).c_str());
    return 1;
  }
  return 0;
}

int run_baselines(int argc, char** argv) {
  CLI::App app{"Text-only baselines on a release's CDQA prompts, scored with the release's evaluator.",
               "covlm eval baselines"};
  std::string release, out, format = "md";
  app.add_option("--release", release, "release folder")->required()->check(CLI::ExistingDirectory);
  app.add_option("--format", format, "md or json")->check(CLI::IsMember({"md", "json"}));
  app.add_option("--out", out, "write the report here (default: stdout)");
  CLI11_PARSE(app, argc, argv);
  try {
    const std::filesystem::path dir(release);
    // A release without annotated views (rules-v1) has no views.jsonl: the label reader reads nothing.
    const auto views = dir / "cdqa_eval/views.jsonl";
    const auto r = eval::text_only_baselines(eval::read_text_file(dir / "cdqa_eval/prompts.jsonl"),
                                             eval::read_text_file(dir / eval::kCdqaReferencesPath),
                                             std::filesystem::exists(views) ? eval::read_text_file(views) : "");
    write_or_print(out, format == "json" ? eval::to_json(r).dump(2) + "\n" : eval::format_baselines_markdown(r));
  } catch (const eval::InputError& e) {
    std::fprintf(stderr, "covlm eval baselines: %zu problem(s) in the input:\n", e.problems.size());
    for (size_t i = 0; i < e.problems.size() && i < 50; ++i)
      std::fprintf(stderr, "  %s\n", eval::describe(e.problems[i]).c_str());
    return 1;
  }
  return 0;
}

int run_cdqa(int argc, char** argv) {
  return run_eval<eval::CdqaReport, eval::CdqaOptions>(
      argc, argv, "cdqa",
      "CDQA accuracy per task and condition over the eligible items; Overall, Best absent, Delta, task groups.",
      [](const std::filesystem::path& rel) { return rel / eval::kCdqaReferencesPath; },
      [](const auto& r, const auto& p, const auto& o) { return eval::evaluate_cdqa_files(r, p, o); },
      [](const eval::CdqaReport& r) { return eval::format_cdqa_markdown(r); });
}

int run_cp(int argc, char** argv) {
  return run_eval<eval::CpReport, eval::CpOptions>(
      argc, argv, "cp", "Cooperative planning: L2 at 0.5-3.0 s (FDE), command accuracy, balanced accuracy, Parse %.",
      [](const std::filesystem::path& rel) { return eval::cp_references_in(rel); },
      [](const auto& r, const auto& p, const auto& o) { return eval::evaluate_cp_files(r, p, o); },
      [](const eval::CpReport& r) { return eval::format_cp_markdown(r); });
}

constexpr Subcommand kEvalCommands[] = {
    {"cdqa", run_cdqa, "score CDQA predictions: accuracy per task and condition, Overall, Best absent, Delta"},
    {"cp", run_cp, "score CP predictions: L2 at 0.5-3.0 s, FDE, command accuracy, balanced accuracy, Parse %"},
    {"baselines", run_baselines, "the text-only baselines of a release's CDQA prompts"},
    {"run", RunEvalModel, "run a VLM on a release's CDQA bundles or CP prompts, store its answers, score them"},
    {"report", RunEvalReport, "the paper's tables and figures for one or more runs side by side"},
};

}  // namespace

int RunEval(int argc, char** argv) {
  return dispatch("covlm eval", "Score predictions against a release the way the paper does.", kEvalCommands, argc,
                  argv);
}

}  // namespace covlm::cli
