// The text-only baselines find what the catalog text gives away: here every roadside-only object
// lies outside the ego camera's field of view, as it does when the ego side labels only what its
// camera sees, and the heuristic must say so.
#include <gtest/gtest.h>

#include <cmath>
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
  const eval::BaselineReport r = eval::text_only_baselines(prompts, refs);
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

}  // namespace
}  // namespace covlm
