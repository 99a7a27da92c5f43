// rules-v3: the rules file's versions and fields, neutral hash tokens O100-O999, the ego-side
// catalog, and labels that read token and distance and never overlap, in a queue of twelve
// vehicles straight ahead.
#include <gtest/gtest.h>

#include <fstream>
#include <regex>
#include <set>

#include <opencv2/imgproc.hpp>

#include "builder/geometry/label_placement.h"
#include "builder/layers/annotated_views.h"
#include "builder/layers/cdqa.h"
#include "builder/paths.h"
#include "builder/rules.h"
#include "builder/util/sha256.h"
#include "eval/run/cdqa_prompt.h"
#include "tests/cdqa_records.h"
#include "tests/fixtures.h"

namespace covlm {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using testing::cdqa_frame;
using testing::cdqa_item;
using testing::cdqa_object;

const Rules& rules() {
  static const Rules r = load_rules(default_rules_path());
  return r;
}
const TemplateSet& templates() {
  static const TemplateSet t = load_templates(templates_dir());
  return t;
}
json v3_file() { return json::parse(read_file_bytes(templates_dir() / "rules-v3.json")); }

// Loads `j` written to a file and returns the error, or "" when it loaded.
std::string load_error(const json& j, const std::string& name) {
  const fs::path p = testing::temp_dir("rules-v3-" + name) / (name + ".json");
  std::ofstream(p) << j.dump(1);
  try {
    load_rules(p);
    return "";
  } catch (const RulesError& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find(p.string()), std::string::npos) << "the error names the file: " << what;
    return what;
  }
}

TEST(RulesV3, DefaultIsV3AndEveryVersionLoads) {
  EXPECT_EQ(default_rules_path().filename(), "rules-v3.json");
  EXPECT_EQ(rules().version, "rules-v3");
  EXPECT_EQ(rules().generation, 3);
  EXPECT_EQ(rules().cdqa.token_scheme, TokenScheme::Sha256Mod900);
  EXPECT_TRUE(rules().cdqa.catalog_ego_grounded_only);
  EXPECT_TRUE(rules().views.label_distance);
  for (const char* v : {"rules-v1", "rules-v2"}) {
    const Rules r = load_rules(templates_dir() / (std::string(v) + ".json"));
    EXPECT_EQ(r.version, v);
    EXPECT_EQ(r.cdqa.token_scheme, TokenScheme::DistanceOrder) << v;
    EXPECT_FALSE(r.cdqa.catalog_ego_grounded_only) << v;
    EXPECT_FALSE(r.views.label_distance) << v;
  }
}

TEST(RulesV3, BadFilesAreRefusedNamingTheField) {
  json j = v3_file();
  j["rules_version"] = "rules-v4";
  EXPECT_NE(load_error(j, "unknown-version").find("'rules_version': unknown version 'rules-v4'"), std::string::npos);

  j = v3_file();
  j["cdqa"]["catalog_max_distanse_m"] = 150.0;  // a typo is not silently ignored
  EXPECT_NE(load_error(j, "typo").find("'cdqa.catalog_max_distanse_m': unknown field"), std::string::npos);
  j = v3_file();
  j["views"]["extra"] = {{"x", 1}};
  EXPECT_NE(load_error(j, "nested").find("'views.extra': unknown field"), std::string::npos);

  json v2 = json::parse(read_file_bytes(templates_dir() / "rules-v2.json"));
  v2["cdqa"]["token_scheme"] = "sha256_mod900";
  EXPECT_NE(load_error(v2, "v3-in-v2").find("'cdqa.token_scheme': not a rules-v2 field (it came with rules-v3"),
            std::string::npos);
  json v1 = json::parse(read_file_bytes(templates_dir() / "rules-v1.json"));
  v1["views"] = v3_file()["views"];
  EXPECT_NE(load_error(v1, "v2-in-v1").find("'views': not a rules-v1 field"), std::string::npos);

  j = v3_file();
  j["cdqa"].erase("catalog_sources");
  EXPECT_NE(load_error(j, "missing").find("'cdqa.catalog_sources': missing"), std::string::npos);
  j = v3_file();
  j["cdqa"]["catalog_sources"] = {"both"};
  EXPECT_NE(load_error(j, "sources").find("'cdqa.catalog_sources'"), std::string::npos);
  j = v3_file();
  j["views"]["label_text"] = "distance";
  EXPECT_NE(load_error(j, "label").find("'views.label_text'"), std::string::npos);

  // Out of range: each names its field and the range.
  const std::vector<std::tuple<std::string, std::string, json>> bad = {
      {"cdqa", "relative_distance_margin_ratio", 1.5},
      {"cdqa", "catalog_max_distance_m", -1.0},
      {"cdqa", "query_max_distance_m", 200.0},  // beyond the catalog
      {"views", "jpeg_quality", 0},
      {"views", "min_text_height_px", 0},
      {"evaluation_decoding", "temperature", -0.5},
  };
  for (const auto& [section, field, value] : bad) {
    j = v3_file();
    j[section][field] = value;
    const std::string e = load_error(j, section + "-" + field);
    EXPECT_NE(e.find("'" + section + "." + field + "'"), std::string::npos) << e;
  }
  j = v3_file();
  j["evidence"]["heading"]["same_max_deg"] = 200.0;
  EXPECT_NE(load_error(j, "heading").find("'evidence.heading.same_max_deg': expected 0 to 180"), std::string::npos);
}

TEST(RulesV3, BadRulesFileIsAUsageErrorAndWritesNothing) {
  json j = v3_file();
  j["cdqa"]["unknown_knob"] = true;
  const fs::path dir = testing::temp_dir("rules-v3-cli");
  std::ofstream(dir / "bad.json") << j.dump();
  int rc = 0;
  const std::string out = testing::run_covlm("build --spd " + dir.string() + " --work " +
                                                 (dir / "work.db").string() + " --rules " + (dir / "bad.json").string(),
                                             &rc);
  EXPECT_EQ(rc, 2) << out;
  EXPECT_NE(out.find("bad.json: field 'cdqa.unknown_knob': unknown field"), std::string::npos) << out;
  for (const auto& e : fs::directory_iterator(dir))
    EXPECT_EQ(e.path().filename(), "bad.json") << "written: " << e.path();
}

uint64_t rank(const std::string& sample_id, const std::string& token) {
  return std::stoull(sha256_hex(sample_id + ":" + token).substr(0, 16), nullptr, 16);
}

TEST(TokensV3, HashNumbersInTheSpecsOrderWithNextFree) {
  std::vector<ObjectRecord> objs;
  for (int i = 0; i < 30; ++i)
    objs.push_back(cdqa_object(i, i % 3 ? SourceView::Both : SourceView::InfraOnly, i, 5.0 + i, MotionState::GoingStraight));
  const std::string sid = cdqa_frame().sample_id;
  const auto cat = build_catalog(sid, objs, rules().cdqa);
  ASSERT_EQ(cat.size(), 30u);
  // The spec's assignment, written out: by hash, 100 + h mod 900, else the next free number.
  std::vector<std::pair<uint64_t, int>> order;
  for (const auto& c : cat) order.push_back({rank(sid, objs[static_cast<size_t>(c.object_index)].coop_token), c.object_index});
  std::sort(order.begin(), order.end());
  std::map<int, std::string> expected;
  std::set<uint64_t> taken;
  for (const auto& [h, idx] : order) {
    uint64_t n = h % 900;
    while (taken.count(n)) n = (n + 1) % 900;
    taken.insert(n);
    expected[idx] = "O" + std::to_string(100 + n);
  }
  std::set<std::string> seen;
  for (const auto& c : cat) {
    EXPECT_EQ(c.token, expected.at(c.object_index));
    EXPECT_TRUE(seen.insert(c.token).second) << "duplicate " << c.token;
  }
  // Nearest first still, and the same objects keep their tokens in another frame order.
  EXPECT_EQ(cat[0].object_index, 0);
  std::vector<ObjectRecord> reversed(objs.rbegin(), objs.rend());
  for (const auto& c : build_catalog(sid, reversed, rules().cdqa))
    EXPECT_EQ(c.token, expected.at(reversed[static_cast<size_t>(c.object_index)].object_index));
}

TEST(TokensV3, AFullTokenSpaceHoldsAndOneMoreIsRefusedNamingTheFrame) {
  std::vector<ObjectRecord> objs;
  for (int i = 0; i < 900; ++i)
    objs.push_back(cdqa_object(i, SourceView::Both, (i % 30) - 15.0, 1.0 + i / 8.0, MotionState::GoingStraight));
  const auto cat = build_catalog("val_000900", objs, rules().cdqa);
  std::set<std::string> tokens;
  for (const auto& c : cat) tokens.insert(c.token);
  EXPECT_EQ(tokens.size(), 900u);  // every number used once: collisions went to the next free one
  EXPECT_EQ(*tokens.begin(), "O100");
  EXPECT_EQ(*tokens.rbegin(), "O999");
  objs.push_back(cdqa_object(900, SourceView::InfraOnly, 0, 140, MotionState::GoingStraight));
  try {
    build_catalog("val_000901", objs, rules().cdqa);
    FAIL() << "901 objects got tokens";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("frame val_000901: 901 catalog-eligible objects"), std::string::npos) << e.what();
  }
}

TEST(CatalogV3, ListsOnlyEgoGroundedObjectsAndNoTextCountsTheOthers) {
  std::vector<ObjectRecord> objs = {
      cdqa_object(0, SourceView::Both, 0, 10, MotionState::GoingStraight, 8.0),
      cdqa_object(1, SourceView::InfraOnly, 2, 20, MotionState::GoingStraight, 15.0),
      cdqa_object(2, SourceView::InfraOnly, -3, 35, MotionState::MovingSlowly, 36.0),
      cdqa_object(3, SourceView::EgoOnly, 5, 50, MotionState::Turning, 40.0),
      cdqa_object(4, SourceView::InfraOnly, -20, 60, MotionState::GoingStraight, 50.0),
  };
  const auto f = build_frame_cdqa(cdqa_frame(), objs, PlanningTarget{}, templates(), rules());
  std::set<std::string> ego, infra;
  for (const auto& c : f.catalog)
    (objs[static_cast<size_t>(c.object_index)].source == SourceView::InfraOnly ? infra : ego).insert(c.token);
  ASSERT_EQ(infra.size(), 3u);
  const std::string o_r = cdqa_item(f, "relative_distance_2").slot_tokens.at(0);
  EXPECT_TRUE(infra.count(o_r));
  for (const auto& b : f.bundles) {
    std::set<std::string> listed;
    for (const auto& c : b["catalog"]) listed.insert(c["token"]);
    EXPECT_EQ(listed, ego);
    EXPECT_EQ(b["catalog_scope"], kEgoSideCatalog);
    // No roadside-only token in the bundle's text but O_r, which its question names.
    for (const auto& t : infra)
      if (t != o_r) {
        EXPECT_EQ(b.dump().find(t), std::string::npos) << t;
      }
  }
  // The references still list every roadside-only object.
  std::set<std::string> answer;
  for (const auto& t : cdqa_item(f, "roadside_only_identities").rule_answer) answer.insert(t);
  EXPECT_EQ(answer, infra);

  // An empty ego side reads as the spec says, in the prompt a model is sent.
  const auto only_infra = build_frame_cdqa(cdqa_frame(), {objs[1], objs[2]}, PlanningTarget{}, templates(), rules());
  EXPECT_TRUE(only_infra.bundles[0]["catalog"].empty());
  EXPECT_NE(evalrun::cdqa_prompt_text(only_infra.bundles[0], "test").find("(no ego-side object in this frame)"),
            std::string::npos);
}

// A queue of twelve vehicles 30-60 m straight ahead on a 1920x1080 image: their boxes overlap
// into one strip, as in the authors' frame 010482. Every label must be placed, read token and
// distance, stay inside the image, and cover no other label.
TEST(ViewsV3, TwelveQueuedVehiclesGetTwelveSeparateLabels) {
  std::vector<views::ViewBox> boxes;
  for (int i = 0; i < 12; ++i) {
    const double d = 30.0 + 2.6 * i;
    const double w = 2600.0 / d, h = 2000.0 / d;  // nearer is larger
    const std::string token = "O" + std::to_string(101 + 73 * i % 899);
    boxes.push_back({token, cv::Rect2d(960 - w / 2 + (i % 3 - 1) * 12.0, 560 - h / 2 - i * 1.5, w, h),
                     token + " " + format_distance(d)});
  }
  std::vector<views::DrawnBox> drawn;
  const cv::Mat src(1080, 1920, CV_8UC3, cv::Scalar(90, 90, 90));
  const cv::Mat out = views::draw_annotated_view(src, boxes, rules().views, &drawn);
  ASSERT_EQ(drawn.size(), 12u);
  const cv::Rect image(0, 0, out.cols, out.rows);
  std::vector<placement::Rect> labels;
  const std::regex text_re(R"(O[1-9][0-9]{2} [0-9]+\.[0-9] m)");
  for (size_t i = 0; i < drawn.size(); ++i) {
    const auto& d = drawn[i];
    EXPECT_TRUE(std::regex_match(d.text, text_re)) << d.text;
    EXPECT_EQ(d.text, boxes[i].text);
    ASSERT_FALSE(d.label.empty()) << d.text << " found no place";
    EXPECT_EQ(d.label & image, d.label) << d.text << " leaves the image";
    EXPECT_GE(d.label.height - 6, rules().views.min_text_height_px);
    labels.push_back({static_cast<float>(d.label.x), static_cast<float>(d.label.y),
                      static_cast<float>(d.label.x + d.label.width), static_cast<float>(d.label.y + d.label.height)});
  }
  EXPECT_EQ(placement::count_overlapping_pairs(labels), 0);
  // The filled labels are really there: the label colour fills each rectangle's corner pixel.
  for (const auto& d : drawn) {
    const cv::Vec3b px = out.at<cv::Vec3b>(d.label.y + 1, d.label.x + d.label.width - 2);
    EXPECT_EQ(px, cv::Vec3b(0, 255, 255)) << d.text;
  }
  // The record is what the release writes.
  const json rec = views::drawn_json(out.size(), drawn);
  EXPECT_EQ(rec["labels"].size(), 12u);
  EXPECT_EQ(rec["labels"][0]["text"], boxes[0].text);
  EXPECT_EQ(rec["size"], json({out.cols, out.rows}));
}

TEST(LabelPlacement, PrefersAboveThenRowsThenAnywhereAndNeverOverlaps) {
  const placement::Rect picture{0, 0, 200, 100};
  // Three boxes at one place: the first label above it, the next above its right end... all apart.
  std::vector<placement::LabelRequest> reqs(20, placement::LabelRequest{{50, 40, 90, 60}, 40, 12});
  const auto placed = placement::place_labels(reqs, picture);
  std::vector<placement::Rect> rects;
  for (const auto& p : placed) {
    ASSERT_TRUE(p.has_value());
    EXPECT_GE(p->label.x0, 0);
    EXPECT_LE(p->label.x1, 200);
    EXPECT_GE(p->label.y0, 0);
    EXPECT_LE(p->label.y1, 100);
    rects.push_back(p->label);
  }
  EXPECT_EQ(rects[0].x0, 50);
  EXPECT_EQ(rects[0].y0, 28);  // above the box
  EXPECT_FALSE(placed[0]->leader);
  EXPECT_TRUE(placed.back()->leader);
  EXPECT_EQ(placement::count_overlapping_pairs(rects), 0);
  // More labels than the picture holds: the rest are refused, never stacked.
  std::vector<placement::LabelRequest> many(60, placement::LabelRequest{{50, 40, 90, 60}, 40, 12});
  const auto crowded = placement::place_labels(many, picture);
  int none = 0;
  rects.clear();
  for (const auto& p : crowded) {
    if (!p) ++none;
    else rects.push_back(p->label);
  }
  EXPECT_GT(none, 0);
  EXPECT_EQ(placement::count_overlapping_pairs(rects), 0);
}

}  // namespace
}  // namespace covlm
