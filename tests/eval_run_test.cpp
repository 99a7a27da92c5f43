// `covlm eval run` and `covlm eval report` against the loopback model server: a small release
// from the synthetic generator (four sequences, so the evaluation split has shuffled controls),
// a model that answers every question right, one that answers garbage, a run killed and resumed,
// and what each condition sends.
#include "tests/model_server.h"
#include "tests/loopback_eval_model.h"

#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>

#include <regex>
#include <set>

#include "builder/vlm/jpeg_pass_through.h"
#include "db/eval_run_db.h"
#include "eval/cdqa_eval.h"
#include "eval/cp_eval.h"
#include "eval/run/charts.h"
#include "eval/run/eval_report.h"
#include "eval/run/eval_run.h"
#include "exports/release.h"

namespace covlm {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using namespace std::chrono_literals;
using testing::ModelServer;
using testing::Reply;
using testing::Seen;

synth::SynthOptions eval_tree() {
  synth::SynthOptions o;
  o.seed = 7;
  o.sequences = 4;
  o.frames = 120;
  o.width = 640;  // room for every rules-v3 label (the label reader reads them all)
  o.height = 360;
  o.images = synth::ImageMode::KeyFrames;
  return o;
}

fs::path spd_root() { return testing::generated_tree("eval-run", eval_tree()) / "V2X-Seq-SPD"; }

// Built once; tests only read it.
const fs::path& release() {
  static const fs::path built = [] {
    const fs::path db = testing::drafted_work_db("eval-run", eval_tree(), "eval-run-db");
    exports::ReleaseOptions o;
    o.work_db = db;
    o.out = testing::temp_dir("eval-run-release") / "release";
    o.include_pending = true;
    exports::write_release(o);
    return o.out;
  }();
  return built;
}

std::vector<json> rows(const fs::path& p) {
  std::vector<json> out;
  std::ifstream in(p);
  for (std::string line; std::getline(in, line);)
    if (!line.empty()) out.push_back(json::parse(line));
  return out;
}

const testing::EvalOracle& oracle() {
  static const testing::EvalOracle o(release(), spd_root());
  return o;
}

Reply perfect(const Seen& s) {
  Reply r;
  r.content = oracle().answer(s.text, s.images);
  return r;
}

// A perfect reader of the labels drawn on the images it is sent (the release's own record of the
// drawing, cdqa_eval/views.jsonl, found by each image's SHA-256): the roadside-only objects are
// the tokens on a later image that the prompt's catalog does not list, the nearest distance the
// smallest of their labels'. It answers nothing else.
class LabelReaderModel {
 public:
  LabelReaderModel() {
    for (const json& r : rows(release() / "cdqa_eval/views.jsonl"))
      labels_[sha256_hex(testing::slurp(release() / r["image"].get<std::string>()))] = r["labels"];
  }
  Reply operator()(const Seen& s) const {
    static const std::regex listed(R"(\n(O[0-9]+): )");
    std::set<std::string> catalog;
    for (auto it = std::sregex_iterator(s.text.begin(), s.text.end(), listed); it != std::sregex_iterator(); ++it)
      catalog.insert((*it)[1].str());
    json tokens = json::array();
    std::string nearest = "N/A";
    double best = 1e18;
    for (size_t i = 1; i < s.images.size(); ++i) {
      const auto l = labels_.find(s.images[i]);
      if (l == labels_.end()) continue;  // the blank: nothing drawn
      for (const auto& x : l->second) {
        const std::string t = x["token"], text = x["text"];
        if (catalog.count(t)) continue;
        tokens.push_back(t);
        const std::string d = text.substr(t.size() + 1);
        if (std::stod(d) < best) best = std::stod(d), nearest = d;
      }
    }
    Reply r;
    r.content = json{{"roadside_only_objects", tokens}, {"nearest_roadside_distance", nearest}}.dump();
    return r;
  }

 private:
  std::map<std::string, json> labels_;  // image SHA-256 -> its labels
};

Reply garbage(const Seen&) {
  Reply r;
  r.content = "I am sorry, I cannot see the images clearly.";
  return r;
}

evalrun::RunOptions run_options(const ModelServer& server, const std::string& name, evalrun::Task task) {
  evalrun::RunOptions o;
  o.release = release();
  o.out = testing::temp_dir("eval-run-" + name) / name;
  o.task = task;
  o.spd_root = spd_root();
  o.split = "val";
  o.client.base_urls = {server.url()};
  o.client.model = "Qwen/Qwen3-VL-32B-Instruct";
  o.client.max_in_flight = 8;
  o.client.backoff_base_s = 0.01;
  o.client.backoff_cap_s = 0.05;
  o.client.total_timeout_s = 10;
  o.log = nullptr;
  return o;
}

TEST(EvalRun, PerfectModelScoresFullMarksOnCdqa) {
  ModelServer server(perfect);
  const auto o = run_options(server, "perfect-cdqa", evalrun::Task::Cdqa);
  const auto r = evalrun::run_model_eval(o);
  EXPECT_EQ(r.requests, static_cast<int64_t>(oracle().cdqa_rows));
  EXPECT_EQ(r.sent, r.requests);
  EXPECT_EQ(r.failed, 0);
  EXPECT_EQ(server.requests(), r.requests);
  ASSERT_EQ(r.served_models, std::vector<std::string>{"served-qwen3-vl"});
  const json& c = r.scores["conditions"];
  for (const char* cond : {"valid", "ego_only", "blank", "shuffled"}) {
    ASSERT_TRUE(c.contains(cond)) << cond;
    const json& overall = c[cond]["groups"]["overall"];
    EXPECT_GT(overall["n"].get<int>(), 0);
    EXPECT_EQ(overall["correct"], overall["n"]) << cond;
    EXPECT_DOUBLE_EQ(overall["acc_pct"].get<double>(), 100.0) << cond;
  }
  // The predictions file is one `covlm eval cdqa` reads, and it scores the same.
  const eval::CdqaReport again =
      eval::evaluate_cdqa_files(release() / eval::kCdqaReferencesPath, o.out / "predictions.jsonl");
  EXPECT_EQ(eval::to_json(again)["conditions"], c);
  // Provenance: the served model, the release's manifest hash, the decoding, the toolkit.
  const json run = json::parse(testing::slurp(o.out / "run.json"));
  EXPECT_EQ(run["model"]["served"][0], "served-qwen3-vl");
  EXPECT_EQ(run["release"]["manifest_sha256"], sha256_hex(testing::slurp(release() / "manifest.json")));
  EXPECT_EQ(run["decoding"]["max_new_tokens"], 256);
  EXPECT_FALSE(run["toolkit_version"].get<std::string>().empty());
  // The release's decoding went out with every request.
  for (const Seen& s : server.seen()) {
    EXPECT_EQ(s.params["temperature"], 0.0);
    EXPECT_EQ(s.params["max_tokens"], 256);
    EXPECT_EQ(s.params["repetition_penalty"], 1.0);
  }
}

// rules-v3: what the views answer, a model that only reads their labels gets; without the
// matched roadside view it gets nothing. The run's scores are the validity report's figures.
TEST(EvalRun, LabelReaderAsAModelScoresWhatTheValidityReportSays) {
  const LabelReaderModel model;
  ModelServer server([&](const Seen& s) { return model(s); });
  const auto o = run_options(server, "label-reader", evalrun::Task::Cdqa);
  const auto r = evalrun::run_model_eval(o);
  EXPECT_EQ(r.failed, 0);
  const json& c = r.scores["conditions"];
  const json validity = json::parse(testing::slurp(release() / "stats/cdqa_validity.json"));
  for (const char* cond : {"valid", "ego_only", "blank", "shuffled"}) {
    for (const char* task : {"roadside_only_objects", "nearest_roadside_distance"}) {
      const double got = c[cond]["objective"][task]["acc_pct"].get<double>();
      if (std::string(cond) == "valid") {
        EXPECT_GE(got, 95.0) << cond << " " << task;
      } else {
        EXPECT_LE(got, 15.0) << cond << " " << task;
      }
      for (const auto& row : validity["rows"])
        if (row["strategy"] == "label_reader" && row["condition"] == cond &&
            row["chosen"][task].get<std::string>().rfind("constant", 0) != 0) {
          EXPECT_NEAR(got, row["task_pct"][task].get<double>(), 0.01) << cond << " " << task;
        }
    }
  }
}

TEST(EvalRun, PerfectModelHasZeroL2OnCp) {
  ModelServer server(perfect);
  const auto o = run_options(server, "perfect-cp", evalrun::Task::Cp);
  const auto r = evalrun::run_model_eval(o);
  EXPECT_EQ(r.failed, 0);
  const json& c = r.scores["conditions"];
  for (const char* cond : {"valid", "ego_only", "blank", "shuffled"}) {
    ASSERT_TRUE(c.contains(cond)) << cond;
    EXPECT_DOUBLE_EQ(c[cond]["parse_pct"].get<double>(), 100.0) << cond;
    EXPECT_DOUBLE_EQ(c[cond]["fde_m"].get<double>(), 0.0) << cond;
    for (const auto& v : c[cond]["waypoint_ADE_each_step"]) EXPECT_DOUBLE_EQ(v.get<double>(), 0.0);
    EXPECT_DOUBLE_EQ(c[cond]["command_accuracy"].get<double>(), 1.0) << cond;
  }
  // The public structured rows, scored by `covlm eval cp` the same way.
  const auto preds = rows(o.out / "predictions.jsonl");
  ASSERT_FALSE(preds.empty());
  EXPECT_TRUE(preds[0].contains("pred_command") && preds[0].contains("pred_waypoints") && preds[0].contains("gt_command"));
  const eval::CpReport again = eval::evaluate_cp_files(eval::cp_references_in(release()), o.out / "predictions.jsonl");
  EXPECT_EQ(eval::to_json(again)["conditions"], c);
}

TEST(EvalRun, GarbageScoresZeroAndKeepsEveryDenominator) {
  ModelServer server(garbage);
  auto o = run_options(server, "garbage-cp", evalrun::Task::Cp);
  const auto cp = evalrun::run_model_eval(o);
  const int refs = static_cast<int>(oracle().cp_rows);
  for (const char* cond : {"valid", "ego_only", "blank", "shuffled"}) {
    const json& s = cp.scores["conditions"][cond];
    EXPECT_EQ(s["n"], refs) << cond;
    EXPECT_EQ(s["parsed"], 0);
    EXPECT_DOUBLE_EQ(s["parse_pct"].get<double>(), 0.0);
    EXPECT_DOUBLE_EQ(s["command_accuracy"].get<double>(), 0.0);
    EXPECT_GT(s["fde_m"].get<double>(), 1.0);  // six zero waypoints against real motion
  }
  o = run_options(server, "garbage-cdqa", evalrun::Task::Cdqa);
  const auto cdqa = evalrun::run_model_eval(o);
  const json eligible = cdqa.scores["eligible"];
  for (const char* cond : {"valid", "ego_only", "blank", "shuffled"}) {
    const json& s = cdqa.scores["conditions"][cond];
    for (const auto& [task, score] : s["objective"].items()) {
      EXPECT_EQ(score["n"], eligible[task]) << cond << " " << task;
      EXPECT_EQ(score["correct"], 0);
      EXPECT_EQ(score["unparseable"], score["n"]);
    }
    EXPECT_DOUBLE_EQ(s["groups"]["overall"]["acc_pct"].get<double>(), 0.0);
  }
}

TEST(EvalRun, EgoOnlySendsOneImageAndTheOthersTwo) {
  ModelServer server(perfect);
  auto o = run_options(server, "images", evalrun::Task::Cdqa);
  o.conditions = {"ego_only"};
  o.limit = 3;
  const auto r = evalrun::run_model_eval(o);
  EXPECT_EQ(r.requests, 3);
  std::set<std::string> egos;
  for (const Seen& s : server.seen()) {
    EXPECT_EQ(s.images.size(), 1u);
    egos.insert(s.images[0]);
  }
  const auto ego_only = server.seen();
  ModelServer both(perfect);
  o = run_options(both, "images-valid", evalrun::Task::Cdqa);
  o.conditions = {"valid"};
  o.limit = 3;
  evalrun::run_model_eval(o);
  for (const Seen& s : both.seen()) {
    ASSERT_EQ(s.images.size(), 2u);
    EXPECT_TRUE(egos.count(s.images[0])) << "the ego view is the same image under both conditions";
    EXPECT_NE(s.images[0], s.images[1]);
  }
  // A --limit run is scored over its frames only: 3 frames' eligible items, all right.
  EXPECT_EQ(r.scores["conditions"]["ego_only"]["groups"]["overall"]["acc_pct"], 100.0);
  EXPECT_LE(r.scores["conditions"]["ego_only"]["groups"]["overall"]["n"].get<int>(), 3 * 5);
  // CP ego-only too; blank sends a black frame of the roadside image's size.
  ModelServer cp(perfect);
  o = run_options(cp, "images-cp", evalrun::Task::Cp);
  o.conditions = {"ego_only", "blank"};
  o.limit = 2;
  evalrun::run_model_eval(o);
  int one = 0, two = 0;
  for (const Seen& s : cp.seen()) (s.images.size() == 1 ? one : two) += 1;
  EXPECT_EQ(one, 2);
  EXPECT_EQ(two, 2);
}

TEST(EvalRun, ResumeAsksOnlyWhatIsNotStoredAndRefusesAnotherModel) {
  ModelServer server(perfect);
  auto o = run_options(server, "resume", evalrun::Task::Cdqa);
  o.limit = 4;
  const auto first = evalrun::run_model_eval(o);
  EXPECT_EQ(first.sent, 16);
  o.limit = 0;
  const auto second = evalrun::run_model_eval(o);
  EXPECT_EQ(second.stored, 16);
  EXPECT_EQ(second.sent, second.requests - 16);
  EXPECT_EQ(server.requests(), second.requests);
  EXPECT_GT(second.asking_seconds, 0);
  EXPECT_LT(second.asking_seconds, second.seconds);
  const auto third = evalrun::run_model_eval(o);
  EXPECT_EQ(third.sent, 0);
  EXPECT_EQ(third.asking_seconds, 0);  // nothing to ask: no client started
  EXPECT_EQ(third.scores, second.scores);
  o.client.model = "m";
  EXPECT_THROW(evalrun::run_model_eval(o), std::runtime_error);
}

TEST(EvalRun, KilledRunResumesWithoutAskingStoredAnswersAgain) {
  ModelServer server([](const Seen& s) {
    Reply r = perfect(s);
    r.delay_ms = 40;
    return r;
  });
  const fs::path dir = testing::temp_dir("eval-run-kill");
  const fs::path out = dir / "run";
  const std::vector<std::string> args = {"eval", "run", "--release", release().string(), "--task", "cdqa",
                                         "--model", "Qwen/Qwen3-VL-32B-Instruct", "--vlm-url", server.url(),
                                         "--max-in-flight", "4", "--out", out.string()};
  const pid_t pid = testing::spawn_covlm(args, dir / "first.log");
  // Kill it once some answers are committed and others are in flight.
  int stored = 0;
  for (int i = 0; i < 400 && stored < 30; ++i) {
    std::this_thread::sleep_for(20ms);
    if (!fs::exists(out / "run.db")) continue;
    try {
      db::Connection c(out / "run.db", db::Connection::ReadOnly{});
      db::Statement s(c, "SELECT COUNT(*) FROM eval_answers");
      stored = s.step() ? s.integer(0) : 0;
    } catch (const std::exception&) {
    }
  }
  ::kill(pid, SIGKILL);
  EXPECT_EQ(testing::wait_exit(pid), 128 + SIGKILL);
  ASSERT_GE(stored, 30);
  std::set<std::string> stored_bodies;
  {
    db::Connection c(out / "run.db", db::Connection::ReadOnly{});
    db::Statement s(c, "SELECT prompt_sha256 FROM request_cache WHERE status = 'ok'");
    while (s.step()) stored_bodies.insert(s.text(0));
  }
  ASSERT_GE(stored_bodies.size(), 30u);
  ASSERT_LT(stored_bodies.size(), oracle().cdqa_rows);
  // Requests the killed process wrote before it died may still reach the server: wait until
  // nothing arrives, so the count below is the second run's alone.
  int before = server.requests();
  for (int quiet = 0; quiet < 3;) {
    std::this_thread::sleep_for(100ms);
    const int now = server.requests();
    quiet = now == before ? quiet + 1 : 0;
    before = now;
  }
  const pid_t again = testing::spawn_covlm(args, dir / "second.log");
  EXPECT_EQ(testing::wait_exit(again), 0) << testing::slurp(dir / "second.log");
  const auto seen = server.seen();
  int resent = 0;
  for (size_t i = static_cast<size_t>(before); i < seen.size(); ++i) resent += stored_bodies.count(seen[i].body_sha256) ? 1 : 0;
  EXPECT_EQ(resent, 0) << "a stored answer was asked again";
  EXPECT_EQ(static_cast<size_t>(server.requests() - before) + stored_bodies.size(), oracle().cdqa_rows);
  const json scores = json::parse(testing::slurp(out / "scores.json"));
  EXPECT_EQ(scores["report"]["conditions"]["valid"]["groups"]["overall"]["acc_pct"], 100.0);
}

TEST(EvalRun, BadReleaseIsNamedAndNothingIsSent) {
  ModelServer server(perfect);
  const fs::path copy = testing::temp_dir("eval-run-bad-release") / "release";
  fs::copy(release(), copy, fs::copy_options::recursive);
  const json first = rows(copy / "cdqa_eval/prompts.jsonl").front();
  const std::string ego = first["images"][0];
  fs::remove(copy / ego.substr(std::string("data/covlm_bench/").size()));
  auto o = run_options(server, "bad", evalrun::Task::Cdqa);
  o.release = copy;
  try {
    evalrun::run_model_eval(o);
    ADD_FAILURE() << "a missing image was not noticed";
  } catch (const std::runtime_error& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("prompts.jsonl:1: field 'images'"), std::string::npos) << what;
    EXPECT_NE(what.find(fs::path(ego).filename().string()), std::string::npos) << what;
  }
  EXPECT_EQ(server.requests(), 0);
  EXPECT_FALSE(fs::exists(o.out)) << "a refused run leaves no folder";
  fs::remove(copy / "manifest.json");
  EXPECT_THROW(evalrun::run_model_eval(o), std::runtime_error);
}

TEST(EvalRun, ReportPrintsBothTablesAndDrawsTheFigures) {
  ModelServer server(perfect);
  ModelServer bad(garbage);
  bad.set_served({"Qwen/Qwen3-VL-32B-Instruct"});
  const auto a = run_options(server, "report-a", evalrun::Task::Cdqa);
  const auto b = run_options(server, "report-b", evalrun::Task::Cp);
  auto c = run_options(bad, "report-c", evalrun::Task::Cdqa);
  evalrun::run_model_eval(a);
  evalrun::run_model_eval(b);
  evalrun::run_model_eval(c);
  const fs::path out = testing::temp_dir("eval-report") / "report";
  int code = 0;
  const std::string printed = testing::run_covlm(
      "eval report '" + a.out.string() + "' '" + b.out.string() + "' '" + c.out.string() + "' --out '" + out.string() + "'",
      &code);
  ASSERT_EQ(code, 0) << printed;
  EXPECT_NE(printed.find("## CDQA"), std::string::npos);
  EXPECT_NE(printed.find("## CP"), std::string::npos);
  EXPECT_NE(printed.find("| served-qwen3-vl (report-a) | 100.0 |"), std::string::npos) << printed;
  const json j = json::parse(testing::slurp(out / "report.json"));
  EXPECT_EQ(j["runs"].size(), 3u);
  for (const char* f : {"figures/cdqa_accuracy_by_condition.png", "figures/cp_l2_by_horizon.png", "figures/cp_fde_by_condition.png"}) {
    const cv::Mat img = cv::imread((out / f).string());
    ASSERT_FALSE(img.empty()) << f;
    EXPECT_EQ(img.cols, 1100);
    // Something was drawn besides the white canvas.
    EXPECT_LT(cv::mean(img)[0], 254.0) << f;
  }
  // A folder that is not a run is refused, naming the file.
  const std::string refused = testing::run_covlm("eval report '" + release().string() + "' --out '" + out.string() + "'", &code);
  EXPECT_NE(code, 0);
  EXPECT_NE(refused.find("run.json"), std::string::npos) << refused;
}

// A server that refuses large bodies: the 413 names the option that shrinks them, the run
// names each request by frame and condition, --image-budget makes the bodies fit (recorded in
// run.json and the request key), and the report marks the incomplete run everywhere.
TEST(EvalRun, ImageBudgetShrinksBodiesAServerRefusesAndTheReportMarksTheIncompleteRun) {
  size_t small_max = 0;
  {
    ModelServer probe(perfect);
    auto p = run_options(probe, "budget-probe", evalrun::Task::Cdqa);
    p.limit = 1;
    p.image_pixel_budget = 16384;
    evalrun::run_model_eval(p);
    for (const Seen& s : probe.seen()) small_max = std::max(small_max, s.body_bytes);
  }
  const size_t too_large = small_max + small_max / 2;
  ModelServer server([too_large](const Seen& s) {
    if (s.body_bytes <= too_large) return perfect(s);
    Reply r;
    r.status = 413;
    r.body = R"({"error": {"message": "request entity too large"}})";
    return r;
  });
  auto o = run_options(server, "budget-413", evalrun::Task::Cdqa);
  o.limit = 2;
  const fs::path log = o.out.parent_path() / "log.txt";
  FILE* f = std::fopen(log.c_str(), "w");
  o.log = f;
  const auto r = evalrun::run_model_eval(o);
  std::fclose(f);
  ASSERT_GT(r.failed, 0);
  EXPECT_LT(r.answered, r.requests);
  const std::string out = testing::slurp(log);
  EXPECT_NE(out.find("/valid: http_error: HTTP 413 from " + server.url() + ": request entity too large (the request body was "),
            std::string::npos)
      << out;
  EXPECT_NE(out.find("bytes, mostly its images: a smaller --image-budget shrinks them)"), std::string::npos) << out;
  EXPECT_NE(out.find(" failed (HTTP 413 "), std::string::npos) << out;

  auto small = run_options(server, "budget-small", evalrun::Task::Cdqa);
  small.limit = 2;
  small.image_pixel_budget = 16384;
  const auto s = evalrun::run_model_eval(small);
  EXPECT_EQ(s.failed, 0);
  EXPECT_EQ(s.answered, s.requests);
  const json run = json::parse(testing::slurp(small.out / "run.json"));
  EXPECT_EQ(run["image_pixel_budget"], 16384);
  EXPECT_EQ(run["answered"]["answered"], s.requests);
  // One run folder, one budget.
  auto mixed = o;
  mixed.image_pixel_budget = 16384;
  mixed.log = nullptr;
  EXPECT_THROW(evalrun::run_model_eval(mixed), std::runtime_error);

  const fs::path rep = testing::temp_dir("eval-report-incomplete") / "report";
  const evalrun::ReportFiles files = evalrun::write_report({o.out, small.out}, rep);
  char share[64];
  std::snprintf(share, sizeof share, "[incomplete: %.1f%% answered]",
                100.0 * static_cast<double>(r.answered) / static_cast<double>(r.requests));
  // The runs table, the main table and each per-condition table name it with its share.
  size_t marks = 0;
  for (size_t at = files.markdown.find(share); at != std::string::npos; at = files.markdown.find(share, at + 1)) ++marks;
  EXPECT_GE(marks, 3u) << files.markdown;
  const json j = json::parse(testing::slurp(rep / "report.json"));
  EXPECT_EQ(j["runs"][0]["complete"], false);
  EXPECT_EQ(j["runs"][1]["complete"], true);
  EXPECT_NE(files.markdown.find("| 16384 |"), std::string::npos) << files.markdown;
  // The legend wraps a long name; it never cuts one.
  const std::string name = "served-qwen3-vl (a-run-folder-with-a-rather-long-name-2026-12-22) " + std::string(share);
  const auto lines = evalrun::legend_lines(name);
  EXPECT_GT(lines.size(), 1u);
  std::string joined, bare;
  for (const auto& l : lines) joined += l;
  for (char c : name) if (c != ' ') bare += c;
  std::erase(joined, ' ');
  EXPECT_EQ(joined, bare);
}

// The run reads only the files its manifest lists, or says which differ; allowed, run.json
// records their actual hashes.
TEST(EvalRun, ModifiedReleaseFilesAreRefusedUnlessAllowedAndThenRecorded) {
  ModelServer server(perfect);
  const fs::path copy = testing::temp_dir("eval-run-modified-release") / "release";
  fs::copy(release(), copy, fs::copy_options::recursive);
  const std::string original = testing::slurp(copy / "cdqa_eval/prompts.jsonl");
  {
    std::ofstream out(copy / "cdqa_eval/prompts.jsonl", std::ios::app);
    out << "\n";
  }
  auto o = run_options(server, "modified", evalrun::Task::Cdqa);
  o.release = copy;
  o.limit = 1;
  try {
    evalrun::run_model_eval(o);
    ADD_FAILURE() << "a modified prompts file was not noticed";
  } catch (const std::runtime_error& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("release file(s) the run reads differ from the manifest"), std::string::npos) << what;
    EXPECT_NE(what.find((copy / "cdqa_eval/prompts.jsonl").string() + ": SHA-256 "), std::string::npos) << what;
    EXPECT_NE(what.find("--allow-modified-release"), std::string::npos) << what;
  }
  EXPECT_EQ(server.requests(), 0);
  EXPECT_FALSE(fs::exists(o.out));
  o.allow_modified_release = true;
  const auto r = evalrun::run_model_eval(o);
  EXPECT_EQ(r.failed, 0);
  const json run = json::parse(testing::slurp(o.out / "run.json"));
  const json& m = run["release"]["modified_files"];
  ASSERT_EQ(m.size(), 1u) << m;
  EXPECT_EQ(m[0]["path"], "cdqa_eval/prompts.jsonl");
  EXPECT_EQ(m[0]["sha256"], sha256_hex(original + "\n"));
  EXPECT_EQ(m[0]["manifest_sha256"], sha256_hex(original));
}

}  // namespace
}  // namespace covlm

namespace covlm {
namespace {

std::string jpeg_of(int w, int h) {
  std::vector<uchar> buf;
  cv::imencode(".jpg", cv::Mat(h, w, CV_8UC3, cv::Scalar(10, 200, 30)), buf);
  return std::string(buf.begin(), buf.end());
}

TEST(JpegPassThrough, OnlyAJpegThatAlreadyFitsIsSentAsItIs) {
  const std::string fits = jpeg_of(320, 192);
  const auto size = vlm::read_jpeg_size(fits);
  ASSERT_TRUE(size);
  EXPECT_EQ(size->width, 320);
  EXPECT_EQ(size->height, 192);
  const auto same = vlm::pass_through_jpeg(fits, 262144);
  ASSERT_TRUE(same);
  EXPECT_EQ(same->jpeg_sha256, sha256_hex(fits));
  EXPECT_EQ(*vlm::base64_decode(same->base64()), fits);
  EXPECT_FALSE(vlm::pass_through_jpeg(fits, 320 * 160));     // over the budget: resized
  EXPECT_FALSE(vlm::pass_through_jpeg(jpeg_of(330, 200), 262144));  // off the 32-pixel grid
  std::string exif = fits;  // an APP1 Exif segment right after SOI
  const std::string app1 = std::string("\xFF\xE1\x00\x0A", 4) + std::string("Exif\0\0", 6) + "MM";
  exif.insert(2, app1);
  ASSERT_TRUE(vlm::read_jpeg_size(exif));
  EXPECT_TRUE(vlm::read_jpeg_size(exif)->exif);
  EXPECT_FALSE(vlm::pass_through_jpeg(exif, 262144));
  EXPECT_FALSE(vlm::read_jpeg_size("not a jpeg"));
  EXPECT_FALSE(vlm::read_jpeg_size(fits.substr(0, 20)));
}

}  // namespace
}  // namespace covlm
