// The release's annotated CDQA views and prompts (rules-v3, the default; v2 built from its own
// file) on a generated tree: each condition's
// prompt names exactly the images it shows and every one exists; the blank is black and of the
// roadside view's size; the shuffled view is the donor's own annotated view; each source JPEG is
// decoded once; rule answers that do not exist are JSON null; the validity report is written and
// checks its targets; the drawing's record matches the images and no two labels overlap;
// a truncated or missing source JPEG fails the export naming the file and leaves nothing behind.
#include <gtest/gtest.h>

#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <regex>
#include <set>
#include <sstream>

#include "builder/build.h"
#include "builder/paths.h"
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
  EXPECT_EQ(strategies, (std::set<std::string>{"best_constant", "catalog_heuristic", "question_tokens", "label_reader"}));
  EXPECT_EQ(conditions, (std::set<std::string>{"valid", "ego_only", "blank", "shuffled"}));
  // Every target is checked with its figure and the strategy that comes closest.
  std::set<std::string> targets;
  bool all_met = true;
  for (const auto& c : v["checks"]) {
    targets.insert(c["target"]);
    EXPECT_TRUE(c["figure"].is_number()) << c.dump();
    EXPECT_FALSE(c["closest_strategy"].get<std::string>().empty()) << c.dump();
    all_met = all_met && c["met"].get<bool>();
  }
  EXPECT_EQ(targets, (std::set<std::string>{"text_only_roadside", "label_reader_valid", "label_reader_controls",
                                            "overall_gain_absent"}));
  EXPECT_EQ(v["passed"], all_met);
  // rules-v3: the text does not answer the roadside tasks; the views do.
  EXPECT_LE(v["max_roadside_task_pct"].get<double>(), 15.0) << v["checks"].dump(1);
  EXPECT_GE(v["label_reader_valid_min_pct"].get<double>(), 95.0) << v["checks"].dump(1);
  const json s = json::parse(slurp(o.out / "stats/validation.json"))["cdqa_text_only_baselines"];
  EXPECT_EQ(s["file"], "stats/cdqa_validity.json");
  EXPECT_EQ(s["passed"], v["passed"]);
}

// The drawing's record (cdqa_eval/views.jsonl): one row per annotated image, every label inside
// its image, none over another, each reading token and distance; the ego view names only
// catalog tokens, and the roadside view's other tokens are roadside-only objects.
TEST(ReleaseViews, ViewRecordsMatchTheImagesAndNoLabelsOverlap) {
  const auto& o = release().options;
  const auto records = read_jsonl(o.out / "cdqa_eval/views.jsonl");
  std::map<std::string, json> by_image;
  for (const auto& r : records) by_image[r["image"]] = r;
  int files = 0;
  for (const auto& e : fs::directory_iterator(o.out / "cdqa_eval/images"))
    if (e.path().filename().string().rfind("blank_", 0) != 0) {
      ++files;
      const std::string rel = "cdqa_eval/images/" + e.path().filename().string();
      ASSERT_TRUE(by_image.count(rel)) << rel;
      const cv::Mat m = cv::imread(e.path().string(), cv::IMREAD_COLOR);
      EXPECT_EQ(by_image[rel]["size"], json({m.cols, m.rows})) << rel;
    }
  EXPECT_EQ(static_cast<int>(records.size()), files);
  const std::regex text_re(R"((O[1-9][0-9]{2}) ([0-9]+\.[0-9] m))");
  int labels = 0;
  for (const auto& r : records) {
    const int w = r["size"][0], h = r["size"][1];
    std::vector<cv::Rect> placed;
    for (const auto& l : r["labels"]) {
      ++labels;
      ASSERT_FALSE(l["label"].is_null()) << r["image"] << " " << l.dump();
      const cv::Rect rect(l["label"][0], l["label"][1], l["label"][2], l["label"][3]);
      EXPECT_EQ(rect & cv::Rect(0, 0, w, h), rect) << r["image"] << " " << l.dump();
      for (const auto& p : placed) EXPECT_TRUE((p & rect).empty()) << r["image"] << " " << l.dump();
      placed.push_back(rect);
      std::smatch m;
      const std::string text = l["text"];
      ASSERT_TRUE(std::regex_match(text, m, text_re)) << text;
      EXPECT_EQ(m[1].str(), l["token"].get<std::string>());
    }
  }
  EXPECT_GT(labels, 0);
  EXPECT_EQ(release().report.view_label_overlaps, 0);
  EXPECT_EQ(release().report.view_labels_unplaced, 0);
  EXPECT_EQ(release().report.view_labels, labels);
  const json stats = json::parse(slurp(o.out / "stats/validation.json"))["annotated_views"];
  EXPECT_EQ(stats["overlapping_label_pairs"], 0);
  EXPECT_EQ(stats["labels"], labels);

  std::map<std::string, std::set<std::string>> roadside_only;  // sample -> reference list
  for (const auto& ref : read_jsonl(o.out / "cdqa_eval/references.jsonl"))
    if (ref["task"] == "roadside_only_objects" && ref["answer"].is_array())
      for (const auto& t : ref["answer"]) roadside_only[ref["sample_id"]].insert(t);
  for (const auto& p : read_jsonl(o.out / "cdqa_eval/prompts.jsonl")) {
    if (p["condition"] != "valid") continue;
    const std::string sid = p["sample_id"];
    std::set<std::string> catalog;
    for (const auto& c : p["catalog"]) catalog.insert(c["token"]);
    for (const auto& c : catalog) EXPECT_FALSE(roadside_only[sid].count(c)) << sid << " lists roadside-only " << c;
    for (const auto& l : by_image.at("cdqa_eval/images/" + sid + ".ego.jpg")["labels"])
      EXPECT_TRUE(catalog.count(l["token"])) << sid << " ego view draws " << l["token"];
    for (const auto& l : by_image.at("cdqa_eval/images/" + sid + ".roadside.jpg")["labels"])
      if (!catalog.count(l["token"])) {
        EXPECT_TRUE(roadside_only[sid].count(l["token"])) << sid << " " << l.dump();
      }
  }
}

// rules-v2 stays buildable and exportable from its own file, and its report says honestly that
// the catalog text answers the roadside tasks.
TEST(ReleaseViews, V2ReleaseStillBuildsAndHonestlyFails) {
  const fs::path db = testing::temp_dir("views-v2-db") / "work.db";
  BuildOptions b;
  b.spd_root = spd_root();
  b.work_db = db;
  b.rules_file = templates_dir() / "rules-v2.json";
  b.stages = {"keyframes", "evidence", "planning", "cdqa"};
  b.log = nullptr;
  run_build(b);
  exports::ReleaseOptions o = train_eval("views-v2", db);
  exports::write_release(o);
  const json v = json::parse(slurp(o.out / "stats/cdqa_validity.json"));
  EXPECT_EQ(v["passed"], false);
  EXPECT_GT(v["max_roadside_task_pct"].get<double>(), 15.0);
  const json m = json::parse(slurp(o.out / "manifest.json"));
  EXPECT_NE(m.dump().find("rules-v2"), std::string::npos);
  // v2's tokens count by distance and its catalog lists every source.
  const auto prompts = read_jsonl(o.out / "cdqa_eval/prompts.jsonl");
  ASSERT_FALSE(prompts.empty());
  EXPECT_FALSE(prompts[0].contains("catalog_scope"));
  if (!prompts[0]["catalog"].empty()) {
    EXPECT_EQ(prompts[0]["catalog"][0]["token"], "O1");
  }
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
