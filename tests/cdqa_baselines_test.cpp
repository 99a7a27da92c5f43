// The text-only baselines find what the catalog text gives away: here every roadside-only object
// lies outside the ego camera's field of view, as it does when the ego side labels only what its
// camera sees, and the heuristic must say so.
#include <gtest/gtest.h>

#include <cmath>
#include <map>
#include <tuple>
#include <string>

#include <nlohmann/json.hpp>

#include "eval/cdqa_baselines.h"

namespace covlm {
namespace {

using json = nlohmann::json;

TEST(CdqaBaselines, AFieldOfViewConeInTheCatalogIsFoundAndFailsTheTargets) {
  std::string prompts, refs;
  for (int f = 0; f < 20; ++f) {
    const std::string sample = "val_" + std::to_string(100 + f);
    // Two ego-grounded objects straight ahead, two roadside-only ones 60 deg off the axis; the
    // nearest roadside-only one is nearer than the ego-grounded ones in half of the frames.
    const double near_ro = f % 2 ? 5.0 + f : 40.0 + f;
    struct O {
      double d, deg;
      bool roadside;
    };
    std::vector<O> objs = {{20.0 + f, 2, false}, {30.0 + f, -5, false}, {near_ro, 60, true}, {90.0, -70, true}};
    std::sort(objs.begin(), objs.end(), [](const O& a, const O& b) { return a.d < b.d; });
    json catalog = json::array(), roadside = json::array();
    std::string ego_token, nearest_ro;
    for (size_t i = 0; i < objs.size(); ++i) {
      const std::string tok = "O" + std::to_string(i + 1);
      const double a = objs[i].deg * M_PI / 180.0;
      catalog.push_back({{"token", tok},
                         {"category", "car"},
                         {"distance_m", objs[i].d},
                         {"position", {std::round(objs[i].d * std::sin(a) * 10) / 10, std::round(objs[i].d * std::cos(a) * 10) / 10}}});
      if (objs[i].roadside) {
        roadside.push_back(tok);
        if (nearest_ro.empty()) {
          char buf[32];
          std::snprintf(buf, sizeof buf, "%.1f m", objs[i].d);
          nearest_ro = buf;
        }
      } else if (ego_token.empty()) {
        ego_token = tok;
      }
    }
    for (const char* cond : {"valid", "ego_only", "blank", "shuffled"}) {
      const json row = {{"sample_id", sample},
                        {"condition", cond},
                        {"split", "val"},
                        {"catalog", catalog},
                        {"tasks",
                         {{{"id", "ego_view_prediction"},
                           {"question", "Will [" + ego_token + "] be closer/farther in 3s?"},
                           {"options", {"A. Closer", "B. Farther", "C. Roughly the same", "D. Unable to determine"}}},
                          {{"id", "roadside_only_objects"}, {"question", "which tokens?"}},
                          {{"id", "nearest_roadside_distance"}, {"question", "nearest?"}}}}};
      prompts += row.dump() + "\n";
    }
    auto ref = [&](const char* task, const char* tpl, const json& answer) {
      refs += json{{"sample_id", sample}, {"split", "val"}, {"task", task}, {"template_id", tpl},
                   {"kind", "objective"}, {"answer", answer}, {"eligible", true}, {"exclusion_reason", ""}}
                  .dump() +
              "\n";
    };
    ref("roadside_only_objects", "roadside_only_identities", roadside);
    ref("nearest_roadside_distance", "nearest_roadside_distance", nearest_ro);
  }
  const eval::BaselineReport r = eval::text_only_baselines(prompts, refs, "");
  bool found = false;
  for (const auto& row : r.rows) {
    if (row.strategy != "catalog_heuristic" || row.condition != "blank") continue;
    found = true;
    EXPECT_DOUBLE_EQ(row.task_pct.at("roadside_only_objects"), 100.0) << row.chosen.at("roadside_only_objects");
    EXPECT_DOUBLE_EQ(row.task_pct.at("nearest_roadside_distance"), 100.0) << row.chosen.at("nearest_roadside_distance");
    EXPECT_NE(row.chosen.at("nearest_roadside_distance").find("field of view"), std::string::npos);
  }
  EXPECT_TRUE(found);
  EXPECT_DOUBLE_EQ(r.max_roadside_task_pct, 100.0);
  EXPECT_FALSE(r.passed);
}

// rules-v3's shape: the catalog lists the ego side only, the roadside view's labels name the
// roadside-only objects with their distances, the question names O_r. The text answers nothing,
// the label reader everything under valid and nothing under the controls.
TEST(CdqaBaselines, LabelReaderAnswersFromTheViewsAndQuestionTokensDoNot) {
  std::string prompts, refs, views;
  const int frames = 20;
  auto tok = [](int f, int k) { return "O" + std::to_string(100 + (f * 37 + k * 211) % 900); };
  for (int f = 0; f < frames; ++f) {
    const std::string sample = "val_" + std::to_string(100 + f);
    const std::string donor = "val_" + std::to_string(100 + (f + 1) % frames);
    const json catalog = json::array({{{"token", tok(f, 0)}, {"category", "car"}, {"distance_m", 12.5}, {"position", {0.0, 12.5}}}});
    // Frame f has one roadside-only object in frame 0, three elsewhere; O_r is the farthest.
    const int n_ro = f == 0 ? 1 : 3;
    json roadside_labels = json::array(), answer = json::array();
    for (int k = 1; k <= n_ro; ++k) {
      char text[48];
      std::snprintf(text, sizeof text, "%s %.1f m", tok(f, k).c_str(), 10.0 * k + f);
      roadside_labels.push_back({{"token", tok(f, k)}, {"text", text}, {"box", {1, 1, 5, 5}}, {"label", {1, 1, 5, 5}}, {"leader", false}});
      answer.push_back(tok(f, k));
    }
    // The ego-grounded object is drawn on the roadside view too (source both).
    roadside_labels.push_back({{"token", tok(f, 0)}, {"text", tok(f, 0) + " 12.5 m"}, {"box", {9, 9, 5, 5}}, {"label", {9, 9, 5, 5}}, {"leader", false}});
    views += json{{"image", "cdqa_eval/images/" + sample + ".roadside.jpg"}, {"labels", roadside_labels}}.dump() + "\n";
    views += json{{"image", "cdqa_eval/images/" + sample + ".ego.jpg"},
                  {"labels", {{{"token", tok(f, 0)}, {"text", tok(f, 0) + " 12.5 m"}, {"box", {9, 9, 5, 5}}, {"label", {9, 9, 5, 5}}, {"leader", false}}}}}
                 .dump() +
             "\n";
    const std::string dir = "p/cdqa_eval/images/";
    for (const char* cond : {"valid", "ego_only", "blank", "shuffled"}) {
      json images = json::array({dir + sample + ".ego.jpg"});
      if (std::string(cond) == "valid") images.push_back(dir + sample + ".roadside.jpg");
      if (std::string(cond) == "blank") images.push_back(dir + "blank_64x64.jpg");
      if (std::string(cond) == "shuffled") images.push_back(dir + donor + ".roadside.jpg");
      const json row = {{"sample_id", sample},
                        {"condition", cond},
                        {"catalog", catalog},
                        {"images", images},
                        {"tasks",
                         {{{"id", "roadside_view_prediction"}, {"question", "Will [" + tok(f, n_ro) + "] be closer/farther in 3s?"}},
                          {{"id", "roadside_only_objects"}, {"question", "which tokens?"}},
                          {{"id", "nearest_roadside_distance"}, {"question", "nearest?"}}}}};
      prompts += row.dump() + "\n";
    }
    char nearest[32];
    std::snprintf(nearest, sizeof nearest, "%.1f m", 10.0 + f);
    for (const auto& [task, tpl, a] : {std::tuple{"roadside_only_objects", "roadside_only_identities", answer},
                                      std::tuple{"nearest_roadside_distance", "nearest_roadside_distance", json(nearest)}})
      refs += json{{"sample_id", sample}, {"split", "val"}, {"task", task}, {"template_id", tpl},
                   {"kind", "objective"}, {"answer", a}, {"eligible", true}, {"exclusion_reason", ""}}
                  .dump() +
              "\n";
  }
  const eval::BaselineReport r = eval::text_only_baselines(prompts, refs, views);
  std::map<std::string, const eval::BaselineRow*> rows;
  for (const auto& row : r.rows) rows[row.strategy + "/" + row.condition] = &row;
  ASSERT_TRUE(rows.count("question_tokens/valid") && rows.count("label_reader/shuffled"));
  EXPECT_DOUBLE_EQ(rows["label_reader/valid"]->task_pct.at("roadside_only_objects"), 100.0);
  EXPECT_DOUBLE_EQ(rows["label_reader/valid"]->task_pct.at("nearest_roadside_distance"), 100.0);
  for (const char* c : {"ego_only", "blank", "shuffled"}) {
    EXPECT_DOUBLE_EQ(rows[std::string("label_reader/") + c]->task_pct.at("roadside_only_objects"), 0.0) << c;
    EXPECT_DOUBLE_EQ(rows[std::string("label_reader/") + c]->task_pct.at("nearest_roadside_distance"), 0.0) << c;
  }
  // [O_r] is the whole answer only in the frame with one roadside-only object.
  EXPECT_DOUBLE_EQ(rows["question_tokens/blank"]->task_pct.at("roadside_only_objects"), 5.0);
  EXPECT_EQ(rows["question_tokens/blank"]->chosen.at("roadside_only_objects"), "tokens the questions name outside the catalog");
  ASSERT_EQ(r.checks.size(), 4u);
  for (const auto& c : r.checks) EXPECT_TRUE(c.met) << c.id << " " << c.figure << " " << c.strategy;
  EXPECT_DOUBLE_EQ(r.label_reader_valid_min_pct, 100.0);
  EXPECT_TRUE(r.passed);
  const json j = eval::to_json(r);
  EXPECT_EQ(j["checks"][0]["target"], "text_only_roadside");
  EXPECT_EQ(j["checks"][0]["closest_strategy"], "question_tokens");
  // Without the drawing's record the reader reads nothing, and the report fails.
  EXPECT_FALSE(eval::text_only_baselines(prompts, refs, "").passed);
}

}  // namespace
}  // namespace covlm
