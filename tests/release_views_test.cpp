// The release's annotated CDQA views and prompts (rules-v2) on a generated tree: each condition's
// prompt names exactly the images it shows and every one exists; the blank is black and of the
// roadside view's size; the shuffled view is the donor's own annotated view; each source JPEG is
// decoded once; rule answers that do not exist are JSON null; the validity report is written;
// a truncated or missing source JPEG fails the export naming the file and leaves nothing behind.
#include <gtest/gtest.h>

#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <set>
#include <sstream>

#include "builder/build.h"
#include "db/work_db.h"
#include "exports/release.h"
#include "tests/fixtures.h"

namespace covlm {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

// The release tests' tree (same key and options: generated once per process).
synth::SynthOptions tree_options() { return testing::release_tree_options(); }

fs::path spd_root() { return testing::generated_tree("release", tree_options()) / "V2X-Seq-SPD"; }

const fs::path& rule_db() {
  static const fs::path built = [] {
    const fs::path p = testing::temp_dir("views-db") / "work.db";
    BuildOptions b;
    b.spd_root = spd_root();
    b.work_db = p;
    b.stages = {"keyframes", "evidence", "planning", "cdqa"};
    b.log = nullptr;
    run_build(b);
    return p;
  }();
  return built;
}

std::vector<json> read_jsonl(const fs::path& p) {
  std::ifstream in(p);
  std::vector<json> out;
  for (std::string line; std::getline(in, line);)
    if (!line.empty()) out.push_back(json::parse(line));
  return out;
}

std::string slurp(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

exports::ReleaseOptions train_eval(const std::string& name, const fs::path& db) {
  exports::ReleaseOptions o;
  o.work_db = db;
  o.out = testing::temp_dir(name) / "release";
  o.eval_split = "train";  // two sequences: shuffled controls exist
  o.include_pending = true;
  return o;
}

struct Release {
  exports::ReleaseOptions options;
  exports::ReleaseReport report;
};
const Release& release() {
  static const Release r = [] {
    Release x{train_eval("views-release", rule_db()), {}};
    x.report = exports::write_release(x.options);
    return x;
  }();
  return r;
}

fs::path in_release(const std::string& path) {
  const auto& o = release().options;
  EXPECT_EQ(path.rfind(o.release_prefix, 0), 0u) << path;
  return o.out / path.substr(o.release_prefix.size());
}

TEST(ReleaseViews, EachConditionNamesExactlyItsImagesAndEveryPathExists) {
  const auto& o = release().options;
  const auto prompts = read_jsonl(o.out / "cdqa_eval/prompts.jsonl");
  ASSERT_FALSE(prompts.empty());
  std::map<std::string, std::string> donor;
  const json controls = json::parse(slurp(o.out / "controls/shuffled.json"));
  for (const auto& a : controls["assignments"]) donor[a["sample_id"]] = a["donor_sample_id"];
  std::map<std::string, int> per_condition;
  const std::string dir = o.release_prefix + "cdqa_eval/images/";
  for (const auto& p : prompts) {
    const std::string s = p["sample_id"], c = p["condition"];
    ++per_condition[c];
    std::vector<std::string> images = p["images"];
    for (const auto& i : images) EXPECT_TRUE(fs::is_regular_file(in_release(i))) << i;
    ASSERT_FALSE(images.empty());
    EXPECT_EQ(images[0], dir + s + ".ego.jpg");
    EXPECT_EQ(p["ego_image"], images[0]);
    EXPECT_EQ(p["decoding"]["temperature"], 0.0);
    EXPECT_EQ(p["decoding"]["repetition_penalty"], 1.0);
    EXPECT_EQ(p["decoding"]["max_new_tokens"], 256);
    EXPECT_EQ(p["decoding"]["image_pixel_budget"], 1048576);
    if (c == "valid") {
      EXPECT_EQ(images, (std::vector<std::string>{dir + s + ".ego.jpg", dir + s + ".roadside.jpg"}));
      EXPECT_EQ(p["roadside_image"]["path"], images[1]);
    } else if (c == "ego_only") {
      EXPECT_EQ(images.size(), 1u);
      EXPECT_EQ(p["roadside_image"]["kind"], "none");
      EXPECT_NE(p["image_note"].get<std::string>().find("No roadside image"), std::string::npos);
    } else if (c == "blank") {
      ASSERT_EQ(images.size(), 2u);
      EXPECT_EQ(images[1].rfind(dir + "blank_", 0), 0u) << images[1];
      // Black, and the size of this frame's roadside view.
      const cv::Mat b = cv::imread(in_release(images[1]).string(), cv::IMREAD_COLOR);
      const cv::Mat r = cv::imread(in_release(dir + s + ".roadside.jpg").string(), cv::IMREAD_COLOR);
      EXPECT_EQ(b.size(), r.size());
      double lo = 0, hi = 0;
      cv::minMaxLoc(b.reshape(1), &lo, &hi);
      EXPECT_EQ(hi, 0.0);
    } else {
      ASSERT_EQ(c, "shuffled");
      ASSERT_EQ(images.size(), 2u);
      EXPECT_EQ(images[1], dir + donor.at(s) + ".roadside.jpg");
      EXPECT_EQ(p["roadside_image"]["donor_sample_id"], donor.at(s));
      EXPECT_NE(slurp(in_release(images[1])), slurp(in_release(dir + s + ".roadside.jpg")));
    }
  }
  EXPECT_EQ(per_condition["valid"], release().report.eval_frames);
  EXPECT_EQ(per_condition["shuffled"], release().report.eval_frames);
  // The CP prompts carry the decoding settings too.
  for (const auto& p : read_jsonl(o.out / "cp_eval/prompts.jsonl")) {
    EXPECT_EQ(p["decoding"]["temperature"], 0.0);
    EXPECT_EQ(p["decoding"]["max_new_tokens"], 256);
    EXPECT_EQ(p["decoding"]["image_pixel_budget"], 262144);
  }
}

TEST(ReleaseViews, ViewsAreAtTheBudgetAndEachSourceIsDecodedOnce) {
  const auto& o = release().options;
  const auto& r = release().report;
  std::set<std::string> frames_drawn;
  int views = 0, blanks = 0;
  for (const auto& e : fs::directory_iterator(o.out / "cdqa_eval/images")) {
    const std::string n = e.path().filename().string();
    if (n.rfind("blank_", 0) == 0) {
      ++blanks;
      continue;
    }
    ++views;
    const cv::Mat m = cv::imread(e.path().string(), cv::IMREAD_COLOR);
    EXPECT_EQ(m.cols % 32, 0) << n;
    EXPECT_EQ(m.rows % 32, 0) << n;
  }
  EXPECT_EQ(r.images_decoded, views);  // one decode per view file: a donor that is evaluated is drawn once
  EXPECT_EQ(r.view_images, views + blanks);
  EXPECT_GE(blanks, 1);
  // Every file is in the manifest.
  const json m = json::parse(slurp(o.out / "manifest.json"));
  int listed = 0;
  for (const auto& f : m["files"])
    if (f["path"].get<std::string>().rfind("cdqa_eval/images/", 0) == 0) ++listed;
  EXPECT_EQ(listed, views + blanks);
}

TEST(ReleaseViews, NullAnswersAreJsonNullEverywhere) {
  const auto& o = release().options;
  int nulls = 0;
  for (const auto& ref : read_jsonl(o.out / "cdqa_eval/references.jsonl")) {
    EXPECT_NE(ref["answer"], json("null")) << ref.dump();
    if (ref["answer"].is_null()) {
      ++nulls;
      EXPECT_FALSE(ref["eligible"].get<bool>());
      EXPECT_FALSE(ref["exclusion_reason"].get<std::string>().empty());
    }
  }
  for (const auto& p : read_jsonl(o.out / "cdqa_eval/prompts.jsonl"))
    EXPECT_EQ(p.dump().find("[none]"), std::string::npos);
  // Nothing registers a not-drafted record as an item: the database has no item for them.
  db::WorkDb w(rule_db());
  for (const auto& f : w.frames())
    for (const auto& i : w.cdqa_items(f.sample_id))
      if (i.answer_source == "rule") {
        EXPECT_NE(i.rule_answer, json("null"));
      }
  (void)nulls;
}

TEST(ReleaseViews, ValidityReportIsWrittenAndSummarised) {
  const auto& o = release().options;
  const json v = json::parse(slurp(o.out / "stats/cdqa_validity.json"));
  ASSERT_TRUE(v.contains("rows")) << v.dump();
  std::set<std::string> strategies, conditions;
  for (const auto& r : v["rows"]) {
    strategies.insert(r["strategy"]);
    conditions.insert(r["condition"]);
    EXPECT_TRUE(r.contains("overall_pct"));
  }
  EXPECT_EQ(strategies, (std::set<std::string>{"best_constant", "catalog_heuristic"}));
  EXPECT_EQ(conditions, (std::set<std::string>{"valid", "ego_only", "blank", "shuffled"}));
  const json s = json::parse(slurp(o.out / "stats/validation.json"))["cdqa_text_only_baselines"];
  EXPECT_EQ(s["file"], "stats/cdqa_validity.json");
  EXPECT_EQ(s["passed"], v["passed"]);
}

// A copy of the tree with one of an evaluation frame's source images cut short or removed.
void expect_export_fails_naming(const std::string& name, bool truncate) {
  const fs::path copy = testing::temp_dir(name) / "V2X-Seq-SPD";
  fs::copy(spd_root(), copy, fs::copy_options::recursive);
  const fs::path db = testing::temp_dir(name + "-db") / "work.db";
  fs::copy_file(rule_db(), db);
  db::WorkDb w(db);
  w.set_meta("spd_root", copy.string());
  const auto prompts = read_jsonl(release().options.out / "cdqa_eval/prompts.jsonl");
  const std::string sample = prompts.at(0)["sample_id"];
  std::string ego;
  for (const auto& f : w.frames())
    if (f.sample_id == sample) ego = f.ego_image;
  ASSERT_FALSE(ego.empty());
  const fs::path victim = copy / ego;
  if (truncate) {
    const std::string bytes = slurp(victim);
    std::ofstream(victim, std::ios::binary | std::ios::trunc) << bytes.substr(0, bytes.size() / 3);
  } else {
    fs::remove(victim);
  }
  exports::ReleaseOptions o = train_eval(name + "-out", db);
  try {
    exports::write_release(o);
    FAIL() << "exported with a broken source image";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find(victim.string()), std::string::npos) << e.what();
  }
  EXPECT_FALSE(fs::exists(o.out));
  for (const auto& e : fs::directory_iterator(o.out.parent_path()))
    ADD_FAILURE() << "left behind: " << e.path();
}

TEST(ReleaseViews, TruncatedSourceJpegFailsNamingTheFile) { expect_export_fails_naming("views-cut", true); }
TEST(ReleaseViews, MissingSourceJpegFailsNamingTheFile) { expect_export_fails_naming("views-gone", false); }

}  // namespace
}  // namespace covlm
