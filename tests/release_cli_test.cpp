// The main job from the command line: build with offline drafts, review one item, export, and
// score predictions with `covlm eval` against the release.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>

#include "builder/build.h"
#include "db/drafts_db.h"
#include "db/work_db.h"
#include "tests/fixtures.h"

namespace covlm {
namespace {
namespace fs = std::filesystem;
using nlohmann::json;

std::string run(const std::string& args, int* rc) { return testing::run_covlm(args, rc); }

std::vector<json> read_jsonl(const fs::path& p) {
  std::ifstream in(p);
  std::vector<json> rows;
  for (std::string line; std::getline(in, line);)
    if (!line.empty()) rows.push_back(json::parse(line));
  return rows;
}

TEST(ReleaseCli, ReviewExportAndEvaluate) {
  synth::SynthOptions so;
  so.seed = 21;
  so.sequences = 3;
  so.frames = 80;
  // rules-v2 draws the annotated views from the key frames' images.
  so.images = synth::ImageMode::KeyFrames;
  so.width = 320;
  so.height = 192;
  const fs::path tree = testing::generated_tree("release-cli", so) / "V2X-Seq-SPD";
  const fs::path dir = testing::temp_dir("release-cli");
  const std::string db = "'" + (dir / "work.db").string() + "'";
  int rc = 0;
  std::string out = run("build --spd '" + tree.string() + "' --work " + db + " --drafter offline", &rc);
  ASSERT_EQ(rc, 0) << out;

  // Nothing reviewed: without --include-pending no drafted layer goes in.
  out = run("export --work " + db + " --out '" + (dir / "strict").string() + "'", &rc);
  ASSERT_EQ(rc, 0) << out;
  EXPECT_TRUE(fs::is_directory(dir / "strict/l4_cot_v1"));
  EXPECT_TRUE(fs::is_empty(dir / "strict/l4_cot_v1"));
  EXPECT_TRUE(fs::is_empty(dir / "strict/index.jsonl"));

  // Pass one L4 rationale and reject another: only the passed one is exported.
  std::string passed, rejected;
  {
    db::WorkDb w(dir / "work.db");
    const auto l4 = db::items(w.conn(), "L4");
    ASSERT_GE(l4.size(), 2u);
    passed = l4[0].item_id;
    rejected = l4[1].item_id;
  }
  ASSERT_EQ((run("review register alice --work " + db, &rc), rc), 0);
  ASSERT_EQ((run("review mark " + passed + " --work " + db + " --reviewer alice --pass", &rc), rc), 0);
  ASSERT_EQ((run("review mark " + rejected + " --work " + db + " --reviewer alice --reject --category 3", &rc), rc), 0);
  out = run("export --work " + db + " --out '" + (dir / "rel").string() + "'", &rc);
  ASSERT_EQ(rc, 0) << out;
  std::vector<std::string> l4_files;
  for (const auto& e : fs::directory_iterator(dir / "rel/l4_cot_v1")) l4_files.push_back(e.path().stem().string());
  EXPECT_EQ(l4_files, std::vector<std::string>{passed.substr(0, passed.size() - 3)});
  const json l4 = json::parse(std::ifstream(dir / "rel/l4_cot_v1" / (l4_files.at(0) + ".json")));
  EXPECT_EQ(l4["review_status"], "pass");
  for (const char* k : {"split", "token", "scene_token", "ego_image", "infra_image", "gt_action", "l4_cot",
                        "critical_object_ids", "infra_only_critical_ids", "input_bundle",
                        "trajectory_grounded_infra_role", "critical_object_table"})
    EXPECT_TRUE(l4.contains(k)) << k;
  EXPECT_EQ(l4["gt_action"]["waypoints"].size(), 6u);

  // Oracle predictions score 100%; blanked answers score less.
  const auto refs = read_jsonl(dir / "rel/cdqa_eval/references.jsonl");
  ASSERT_FALSE(refs.empty());
  {
    std::ofstream p(dir / "cdqa.jsonl");
    for (const char* cond : {"valid", "blank"})
      for (const auto& r : refs)
        p << json{{"sample_id", r["sample_id"]}, {"condition", cond}, {"task", r["task"]},
                  {"answer", std::string(cond) == "valid" ? r["answer"] : json("N/A")}}
                 .dump()
          << "\n";
  }
  out = run("eval cdqa --release '" + (dir / "rel").string() + "' --pred '" + (dir / "cdqa.jsonl").string() +
                "' --format json",
            &rc);
  ASSERT_EQ(rc, 0) << out;
  const json cj = json::parse(out);
  const json& valid = cj["conditions"]["valid"]["groups"]["overall"];
  EXPECT_EQ(valid["correct"], valid["n"]);
  EXPECT_GT(valid["n"].get<int>(), 0);
  EXPECT_LT(cj["conditions"]["blank"]["groups"]["overall"]["correct"].get<int>(), valid["n"].get<int>());

  // The CP references hold every CP example; the index only the one passed rationale.
  EXPECT_EQ(read_jsonl(dir / "rel/index.jsonl").size(), 1u);
  const auto index = read_jsonl(dir / "rel/cp_eval/references.jsonl");
  {
    std::ofstream p(dir / "cp.jsonl");
    for (const auto& r : index)
      if (r["split"] == "val")
        p << json{{"sample_id", r["sample_id"]}, {"text", "```json\n" + json{{"command", r["command"]}, {"waypoints", r["waypoints"]}}.dump() + "\n```"}}.dump()
          << "\n";
  }
  out = run("eval cp --release '" + (dir / "rel").string() + "' --pred '" + (dir / "cp.jsonl").string() + "' --format json", &rc);
  ASSERT_EQ(rc, 0) << out;
  const json pj = json::parse(out)["conditions"]["valid"];
  EXPECT_EQ(pj["parse_pct"], 100.0);
  EXPECT_EQ(pj["command_accuracy"], 1.0);
  EXPECT_EQ(pj["fde_m"], 0.0);

  // Bad predictions get a message naming the file and line.
  std::ofstream(dir / "bad.jsonl") << "{\"sample_id\": 3}\n";
  out = run("eval cp --release '" + (dir / "rel").string() + "' --pred '" + (dir / "bad.jsonl").string() + "'", &rc);
  EXPECT_NE(rc, 0);
  EXPECT_NE(out.find("bad.jsonl:1"), std::string::npos) << out;
}

}  // namespace
}  // namespace covlm
