// Annotated CDQA views and the validity table: exports a built work database twice (pending items
// included) with the views drawn on --threads workers, and prints the time to draw them, the
// source JPEGs decoded (each once), whether the two releases are byte-identical (manifests and
// every file's hash), and the text-only baselines of the release. One line per figure, then the
// baseline table.
//
//   ./build/covlm synth --out /tmp/paper-img --sequences 95 --frames 182 --images keyframes --seed 11
//   ./build/covlm build --spd /tmp/paper-img/V2X-Seq-SPD --work /tmp/paper-img/work.db --drafter offline
//   ./build/bench_views --work /tmp/paper-img/work.db --threads 2
#include <CLI/CLI.hpp>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "eval/answer_normalize.h"
#include "eval/cdqa_baselines.h"
#include "exports/release.h"

namespace {
namespace fs = std::filesystem;

std::string slurp(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"Annotated-view drawing time, decodes, determinism and the validity table of a release"};
  fs::path work, out = fs::temp_directory_path() / "covlm-bench-views";
  int threads = 2;
  app.add_option("--work", work, "a built work database")->required()->check(CLI::ExistingFile);
  app.add_option("--out", out, "scratch folder (replaced)");
  app.add_option("--threads", threads, "view workers")->capture_default_str();
  CLI11_PARSE(app, argc, argv);
  fs::remove_all(out);
  fs::create_directories(out);

  covlm::exports::ReleaseOptions o;
  o.work_db = work;
  o.include_pending = true;
  o.threads = threads;
  covlm::exports::ReleaseReport r[2];
  for (int i = 0; i < 2; ++i) {
    o.out = out / ("release" + std::to_string(i + 1));
    r[i] = covlm::exports::write_release(o);
    std::printf("views  export%d  eval_frames=%d  view_images=%lld  images_decoded=%lld  view_seconds=%.2f  "
                "export_seconds=%.2f  threads=%d\n",
                i + 1, r[i].eval_frames, static_cast<long long>(r[i].view_images),
                static_cast<long long>(r[i].images_decoded), r[i].view_seconds, r[i].seconds, threads);
  }
  std::printf("views  labels=%lld  overlapping_label_pairs=%lld  labels_without_place=%lld  leader_lines=%lld\n",
              static_cast<long long>(r[0].view_labels), static_cast<long long>(r[0].view_label_overlaps),
              static_cast<long long>(r[0].view_labels_unplaced), static_cast<long long>(r[0].view_leader_lines));
  // Decoded once: one decode per view file (a frame's ego and roadside image each at most once).
  const long long blanks = [&] {
    long long n = 0;
    for (const auto& e : fs::directory_iterator(out / "release1" / "cdqa_eval/images"))
      n += e.path().filename().string().rfind("blank_", 0) == 0;
    return n;
  }();
  std::printf("views  decoded_once  %s  (decoded=%lld, view files=%lld)\n",
              r[0].images_decoded == r[0].view_images - blanks ? "yes" : "NO",
              static_cast<long long>(r[0].images_decoded), static_cast<long long>(r[0].view_images - blanks));
  const bool same = slurp(out / "release1/manifest.json") == slurp(out / "release2/manifest.json");
  std::printf("views  byte_identical  %s  (manifest with every file's sha256)\n", same ? "yes" : "NO");

  const auto rep = covlm::eval::text_only_baselines(
      covlm::eval::read_text_file(out / "release1/cdqa_eval/prompts.jsonl"),
      covlm::eval::read_text_file(out / "release1/cdqa_eval/references.jsonl"),
      fs::exists(out / "release1/cdqa_eval/views.jsonl")
          ? covlm::eval::read_text_file(out / "release1/cdqa_eval/views.jsonl") : std::string());
  std::printf("validity  max_roadside_task_pct=%.1f  label_reader_valid_min_pct=%.1f  "
              "label_reader_control_max_pct=%.1f  max_overall_gain_absent_pp=%.1f  passed=%s\n",
              rep.max_roadside_task_pct, rep.label_reader_valid_min_pct, rep.label_reader_control_max_pct,
              rep.max_overall_gain_absent_pp, rep.passed ? "yes" : "NO");
  std::printf("\n%s", covlm::eval::format_baselines_markdown(rep).c_str());
  return same ? 0 : 1;
}
