// Export and evaluation times: writes the release of a built work database (pending items
// included), makes prediction files from its references (a fixed share perturbed, so scoring
// does real work), and times `eval cdqa` and `eval cp` on them. One line per figure.
//
//   ./build/covlm synth --out /tmp/paper --sequences 95 --frames 182 --images none --seed 11
//   ./build/covlm build --spd /tmp/paper/V2X-Seq-SPD --work /tmp/paper/work.db --drafter offline
//   ./build/bench_release --work /tmp/paper/work.db
#include <CLI/CLI.hpp>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "eval/cdqa_eval.h"
#include "eval/cp_eval.h"
#include "exports/release.h"

namespace {
namespace fs = std::filesystem;
using json = nlohmann::json;
using Clock = std::chrono::steady_clock;

double since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

std::vector<json> read_jsonl(const fs::path& p) {
  std::ifstream in(p);
  std::vector<json> rows;
  for (std::string line; std::getline(in, line);)
    if (!line.empty()) rows.push_back(json::parse(line));
  return rows;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"Release export and evaluation times"};
  fs::path work, out = fs::temp_directory_path() / "covlm-bench-release";
  app.add_option("--work", work, "a work database with drafts")->required()->check(CLI::ExistingFile);
  app.add_option("--out", out, "scratch folder (replaced)");
  CLI11_PARSE(app, argc, argv);
  fs::remove_all(out);
  fs::create_directories(out);

  covlm::exports::ReleaseOptions o;
  o.work_db = work;
  o.out = out / "release";
  o.include_pending = true;
  const covlm::exports::ReleaseReport r = covlm::exports::write_release(o);
  std::printf("release  export  frames=%d  cp_examples=%d  l2=%d  l3=%d  l4=%d  files=%d  mb=%.1f  seconds=%.2f\n", r.frames,
              r.cp_examples, r.l2, r.l3, r.l4, r.files, static_cast<double>(r.bytes) / 1e6, r.seconds);
  o.out = out / "release2";
  const auto t2 = Clock::now();
  covlm::exports::write_release(o);
  std::printf("release  export_again  seconds=%.2f\n", since(t2));

  // Predictions: every 7th answer wrong, every 11th CP example unparseable.
  const auto refs = read_jsonl(o.out / "cdqa_eval/references.jsonl");
  std::ofstream cdqa(out / "cdqa_pred.jsonl");
  size_t k = 0, answers = 0;
  for (const char* cond : {"valid", "ego_only", "blank", "shuffled"})
    for (const auto& ref : refs) {
      json a = ref["answer"];
      if (++k % 7 == 0) a = a.is_array() ? json::array() : json("N/A");
      cdqa << json{{"sample_id", ref["sample_id"]}, {"condition", cond}, {"task", ref["task"]}, {"answer", a}}.dump() << "\n";
      ++answers;
    }
  cdqa.close();
  const auto index = read_jsonl(covlm::eval::cp_references_in(o.out));
  std::ofstream cp(out / "cp_pred.jsonl");
  size_t cp_rows = 0;
  for (const auto& row : index) {
    if (row["split"] != "val") continue;
    if (++cp_rows % 11 == 0) {
      cp << json{{"sample_id", row["sample_id"]}, {"text", "I would slow down a little."}}.dump() << "\n";
      continue;
    }
    json w = row["waypoints"];
    for (auto& p : w) p[0] = p[0].get<double>() + 0.3;
    cp << json{{"sample_id", row["sample_id"]}, {"token", row["token"]}, {"split", "val"}, {"pred_waypoints", w},
               {"gt_waypoints", row["waypoints"]}, {"pred_command", row["command"]}, {"gt_command", row["command"]}}
              .dump()
       << "\n";
  }
  cp.close();

  auto t = Clock::now();
  const auto cr = covlm::eval::evaluate_cdqa_files(o.out / covlm::eval::kCdqaReferencesPath, out / "cdqa_pred.jsonl");
  const double cdqa_s = since(t);
  t = Clock::now();
  const auto pr = covlm::eval::evaluate_cp_files(covlm::eval::cp_references_in(o.out), out / "cp_pred.jsonl");
  const double cp_s = since(t);
  std::printf("eval  cdqa  answers=%zu  seconds=%.3f\n", answers, cdqa_s);
  std::printf("eval  cp  predictions=%zu  seconds=%.3f\n", cp_rows, cp_s);
  std::printf("eval  cdqa_overall_valid  %s\n", covlm::eval::to_json(cr).value("overall", json()).dump().substr(0, 200).c_str());
  (void)pr;
  fs::remove_all(out);
  return 0;
}
