// The rule layers against the generator's ground truth (the acceptance tests).
#include <gtest/gtest.h>

#include <cstdio>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <set>

#include "builder/build.h"
#include "builder/layers/categories.h"
#include "builder/spd/reader.h"
#include "builder/synth/truth.h"
#include "db/stats.h"
#include "db/work_db.h"
#include "exports/l1_files.h"
#include "tests/fixtures.h"

namespace covlm {
namespace {
namespace fs = std::filesystem;
using synth::SynthOptions;

SynthOptions base_options(uint64_t seed = 11) {
  SynthOptions o;
  o.seed = seed;
  o.sequences = 4;
  o.frames = 120;
  o.width = 480;
  o.height = 270;
  o.images = synth::ImageMode::None;
  return o;
}

struct Built {
  fs::path tree, db;
  synth::Truth truth;
};

Built build(const std::string& key, const SynthOptions& o, int threads = 0, bool allow_problems = false) {
  Built b;
  b.tree = testing::generated_tree(key, o);
  b.db = testing::temp_dir("db-" + key + "-" + std::to_string(threads)) / "work.db";
  BuildOptions bo;
  bo.spd_root = b.tree / "V2X-Seq-SPD";
  bo.work_db = b.db;
  bo.threads = threads;
  bo.log = nullptr;
  bo.allow_problems = allow_problems;
  run_build(bo);
  b.truth = synth::load_truth(b.tree / "ground-truth");
  return b;
}

std::string truth_view(const synth::TruthObject& t) {
  return t.visible_ego && t.visible_infra ? "both" : t.visible_ego ? "ego_only" : t.visible_infra ? "infra_only" : "unmatched";
}

// Fraction of the key frames' cooperative objects whose source view equals the true visibility.
double source_agreement(const Built& b, int* compared = nullptr) {
  std::map<std::pair<std::string, std::string>, const synth::TruthObject*> truth;
  for (const auto& t : b.truth.objects)
    if (t.labelled) truth[{t.vehicle_frame, t.token}] = &t;
  db::WorkDb wdb(b.db);
  int agree = 0, n = 0;
  for (const auto& f : wdb.frames())
    for (const auto& o : wdb.objects(f.sample_id)) {
      auto it = truth.find({f.vehicle_frame, o.coop_token});
      if (it == truth.end()) continue;
      ++n;
      agree += truth_view(*it->second) == source_view_name(o.source);
    }
  if (compared) *compared = n;
  return n ? static_cast<double>(agree) / n : 0.0;
}

TEST(BuildTruth, SourceViewsAgreeWithTrueVisibility) {
  int n = 0;
  const Built noisy = build("default", base_options());
  const double a = source_agreement(noisy, &n);
  std::printf("source-view agreement, default noise: %.2f%% of %d objects\n", 100 * a, n);
  EXPECT_GT(n, 500);
  EXPECT_GE(a, 0.97);

  SynthOptions off = base_options();
  off.noise = synth::NoiseMode::Off;
  const Built clean = build("noise-off", off);
  const double c = source_agreement(clean, &n);
  std::printf("source-view agreement, noise off: %.2f%% of %d objects\n", 100 * c, n);
  EXPECT_DOUBLE_EQ(c, 1.0);
}

TEST(BuildTruth, MotionStatesAgreeWithScriptedBehaviour) {
  const Built b = build("default", base_options());
  std::map<std::pair<std::string, std::string>, const synth::TruthObject*> truth;
  for (const auto& t : b.truth.objects)
    if (t.labelled) truth[{t.vehicle_frame, t.token}] = &t;
  db::WorkDb wdb(b.db);
  int agree = 0, n = 0;
  std::map<std::string, int> confusions;
  for (const auto& f : wdb.frames())
    for (const auto& o : wdb.objects(f.sample_id)) {
      auto it = truth.find({f.vehicle_frame, o.coop_token});
      if (it == truth.end() || it->second->near_track_end || !it->second->behaviour_stable) continue;
      ++n;
      const bool ok = it->second->behaviour == motion_state_name(o.motion);
      agree += ok;
      if (!ok) ++confusions[it->second->behaviour + " -> " + std::string(motion_state_name(o.motion))];
    }
  std::printf("motion-state agreement away from track ends: %.2f%% of %d observations\n",
              n ? 100.0 * agree / n : 0.0, n);
  for (const auto& [k, v] : confusions) std::printf("  %s: %d\n", k.c_str(), v);
  EXPECT_GT(n, 300);
  EXPECT_GE(static_cast<double>(agree) / n, 0.95);
}

TEST(BuildTruth, CommandEqualsScriptedManeuverOnCleanKeyFrames) {
  const Built b = build("default", base_options());
  std::map<std::string, const synth::TruthEgo*> ego;
  for (const auto& e : b.truth.ego) ego[e.vehicle_frame] = &e;
  db::WorkDb wdb(b.db);
  int n = 0;
  for (const auto& f : wdb.frames()) {
    const auto* t = ego.at(f.vehicle_frame);
    const auto plan = wdb.plan(f.sample_id);
    ASSERT_TRUE(plan.has_value());
    if (!t->clean || !plan->complete) continue;
    ++n;
    EXPECT_EQ(command_name(plan->command), t->maneuver) << f.sample_id;
  }
  std::printf("clean key frames compared: %d\n", n);
  EXPECT_GT(n, 10);
}

TEST(BuildTruth, StraightConstantSpeedWaypointsAreAnalytic) {
  SynthOptions o = base_options(5);
  o.sequences = 2;
  o.ego_script = synth::EgoScriptKind::Straight;
  o.ego_speed = 9.0;
  const Built b = build("straight", o);
  db::WorkDb wdb(b.db);
  int n = 0;
  for (const auto& f : wdb.frames()) {
    const auto plan = wdb.plan(f.sample_id);
    if (!plan || !plan->complete) continue;
    ++n;
    for (int i = 0; i < 6; ++i) {
      EXPECT_NEAR(plan->waypoints[static_cast<size_t>(i)].x(), 0.0, 0.01) << f.sample_id;
      EXPECT_NEAR(plan->waypoints[static_cast<size_t>(i)].y(), 9.0 * 0.5 * (i + 1), 0.01) << f.sample_id;
    }
    EXPECT_EQ(plan->command, Command::GoStraight);
  }
  EXPECT_GT(n, 5);
}

TEST(BuildTruth, RightTurnGivesPositiveLateral) {
  SynthOptions o = base_options(6);
  o.sequences = 1;
  o.ego_script = synth::EgoScriptKind::RightTurn;
  const Built b = build("right-turn", o);
  std::map<std::string, const synth::TruthEgo*> ego;
  for (const auto& e : b.truth.ego) ego[e.vehicle_frame] = &e;
  db::WorkDb wdb(b.db);
  int n = 0;
  for (const auto& f : wdb.frames()) {
    const auto plan = wdb.plan(f.sample_id);
    if (!plan || !plan->complete || !ego.at(f.vehicle_frame)->clean ||
        ego.at(f.vehicle_frame)->maneuver != "TURN_RIGHT")
      continue;
    ++n;
    EXPECT_GT(plan->waypoints[5].x(), 1.0) << f.sample_id;
    EXPECT_EQ(plan->command, Command::TurnRight) << f.sample_id;
  }
  EXPECT_GT(n, 0);
}

// Every table's rows, in a fixed order, as text: the whole content of the rule layers.
std::string dump_tables(const fs::path& path) {
  db::WorkDb wdb(path);
  std::string out;
  for (const char* sql : {"SELECT * FROM frames ORDER BY sample_id", "SELECT * FROM objects ORDER BY sample_id, object_index",
                          "SELECT * FROM plans ORDER BY sample_id", "SELECT * FROM catalog ORDER BY sample_id, position",
                          "SELECT * FROM cdqa_items ORDER BY sample_id, position",
                          "SELECT * FROM eval_bundles ORDER BY sample_id, position",
                          "SELECT * FROM stage_progress ORDER BY stage, sequence_id"}) {
    db::Statement s(wdb.conn(), sql);
    while (s.step()) {
      for (int c = 0; c < s.column_count(); ++c) out += s.text(c) + "|";
      out += "\n";
    }
  }
  return out;
}

TEST(BuildTruth, OutputIndependentOfThreadCount) {
  const Built one = build("default", base_options(), 1);
  const Built two = build("default", base_options(), 2);
  const std::string a = dump_tables(one.db), b = dump_tables(two.db);
  EXPECT_GT(a.size(), 10000u);
  EXPECT_EQ(a, b);
}

TEST(BuildTruth, StagesResumeAndRunAlone) {
  const fs::path tree = testing::generated_tree("default", base_options());
  const fs::path full = testing::temp_dir("resume-full") / "work.db";
  const fs::path staged = testing::temp_dir("resume-staged") / "work.db";
  BuildOptions o;
  o.spd_root = tree / "V2X-Seq-SPD";
  o.log = nullptr;
  o.work_db = full;
  run_build(o);
  o.work_db = staged;
  o.stages = {"cdqa"};
  EXPECT_THROW(run_build(o), std::runtime_error);  // needs keyframes first
  for (const char* s : {"keyframes", "planning", "evidence", "cdqa"}) {
    o.stages = {s};
    run_build(o);
  }
  EXPECT_EQ(dump_tables(full), dump_tables(staged));
  // A rerun finds everything done.
  o.stages = {"keyframes", "evidence", "planning", "cdqa"};
  const auto again = run_build(o);
  for (const auto& s : again.stages) {
    EXPECT_EQ(s.sequences_run, 0) << s.stage;
    EXPECT_GT(s.sequences_skipped, 0) << s.stage;
  }
  // Losing one sequence's progress (as a kill mid-stage would) redoes only that sequence.
  {
    db::WorkDb wdb(staged);
    db::Statement del(wdb.conn(), "DELETE FROM stage_progress WHERE stage = 'evidence' AND sequence_id = "
                                  "(SELECT MIN(sequence_id) FROM stage_progress)");
    del.run();
  }
  const auto resumed = run_build(o);
  EXPECT_EQ(resumed.stages[1].sequences_run, 1);
  EXPECT_EQ(resumed.stages[3].sequences_run, 1);  // cdqa reads evidence
  EXPECT_EQ(resumed.stages[2].sequences_run, 0);  // planning does not
  EXPECT_EQ(dump_tables(full), dump_tables(staged));
}

TEST(BuildTruth, ShortSequenceHasNoCpExamples) {
  SynthOptions o = base_options(8);
  o.sequences = 2;
  o.frames_per_sequence = {25, 0};  // 2.5 s, then the default
  const Built b = build("short", o);
  db::WorkDb wdb(b.db);
  const auto seqs = wdb.sequences();
  ASSERT_EQ(seqs.size(), 2u);
  const auto short_frames = wdb.frames(seqs[0]);
  ASSERT_FALSE(short_frames.empty());
  for (const auto& f : short_frames) {
    EXPECT_FALSE(f.complete_horizon);
    for (const auto& it : wdb.cdqa_items(f.sample_id)) {
      if (it.template_id == "maneuver_choice") {
        EXPECT_FALSE(it.eligible);
      }
    }
  }
}

TEST(BuildTruth, FrameWithoutRoadsideOnlyObjects) {
  SynthOptions o = base_options(9);
  o.sequences = 1;
  o.no_roadside_only = true;
  const Built b = build("no-roadside-only", o);
  db::WorkDb wdb(b.db);
  int frames = 0;
  for (const auto& f : wdb.frames()) {
    bool any = false;
    for (const auto& ob : wdb.objects(f.sample_id)) any |= ob.source == SourceView::InfraOnly;
    if (any) continue;
    ++frames;
    for (const auto& it : wdb.cdqa_items(f.sample_id)) {
      if (it.template_id == "roadside_only_identities") {
        EXPECT_EQ(it.rule_answer, nlohmann::json::array());
      } else if (it.template_id == "nearest_roadside_distance") {
        EXPECT_EQ(it.rule_answer, "N/A");
      } else if (it.template_id == "relative_distance_2") {
        EXPECT_FALSE(it.eligible);
      }
    }
  }
  EXPECT_GT(frames, 0);
}

TEST(BuildTruth, TrackWithOneObservationIsUnknown) {
  SynthOptions o = base_options(10);
  o.sequences = 1;
  o.single_frame_actor = true;
  const Built b = build("single-frame", o);
  // The single-frame actor's cooperative track id appears in exactly one frame's labels.
  std::map<std::string, int> appearances;
  for (const auto& t : b.truth.objects)
    if (t.labelled) ++appearances[t.track_id];
  db::WorkDb wdb(b.db);
  int n = 0;
  for (const auto& f : wdb.frames())
    for (const auto& ob : wdb.objects(f.sample_id)) {
      if (appearances[ob.track_id] != 1) continue;
      ++n;
      EXPECT_EQ(ob.motion, MotionState::Unknown);
      EXPECT_EQ(ob.track_frames_in_window, 1);
      EXPECT_FALSE(ob.future_distance_m.has_value());
    }
  EXPECT_GT(n, 0);
}

TEST(BuildTruth, KeyFrameWithMissingRoadsideFrame) {
  // Copy a tree and drop one paired roadside frame from its data_info.
  const fs::path src = testing::generated_tree("default", base_options());
  const fs::path dst = testing::temp_dir("missing-roadside");
  fs::copy(src / "V2X-Seq-SPD", dst / "V2X-Seq-SPD", fs::copy_options::recursive);
  const fs::path info = dst / "V2X-Seq-SPD/infrastructure-side/data_info.json";
  auto j = nlohmann::ordered_json::parse(std::ifstream(info));
  auto coop = nlohmann::ordered_json::parse(std::ifstream(dst / "V2X-Seq-SPD/cooperative/data_info.json"));
  const std::string victim = coop[0]["infrastructure_frame"];  // the first key frame's pair
  nlohmann::ordered_json kept = nlohmann::ordered_json::array();
  for (const auto& r : j)
    if (r["frame_id"] != victim) kept.push_back(r);
  std::ofstream(info) << kept.dump();

  BuildOptions bo;
  bo.spd_root = dst / "V2X-Seq-SPD";
  bo.work_db = dst / "work.db";
  bo.log = nullptr;
  EXPECT_THROW(run_build(bo), std::runtime_error);  // the reader's problem is reported
  bo.allow_problems = true;
  const auto rep = run_build(bo);
  EXPECT_FALSE(rep.problems.empty());
  db::WorkDb wdb(bo.work_db);
  const auto frames = wdb.frames();
  ASSERT_FALSE(frames.empty());
  const auto& f = frames.front();
  EXPECT_EQ(f.infra_frame, victim);
  EXPECT_FALSE(f.roadside_present);
  EXPECT_EQ(f.infra_image, "");
  for (const auto& ob : wdb.objects(f.sample_id)) {
    EXPECT_NE(ob.source, SourceView::InfraOnly);
    EXPECT_NE(ob.source, SourceView::Both);
  }
}

TEST(BuildTruth, StatsAndL1FilesHaveThePublicFieldNames) {
  const Built b = build("default", base_options());
  db::WorkDb wdb(b.db);
  const auto st = db::rule_layer_stats(wdb);
  EXPECT_GT(st["frames"]["total"].get<int64_t>(), 0);
  EXPECT_TRUE(st["frames"]["by_split"].contains("train"));
  EXPECT_TRUE(st["frames"]["by_split"].contains("val"));
  const double share = st["objects"]["infra_only_share"].get<double>();
  std::printf("roadside-only share: %.1f%%, frames with roadside-only evidence: %.1f%%\n", 100 * share,
              100 * st["roadside_only_per_frame"]["frames_with_any_share"].get<double>());
  EXPECT_GT(share, 0.25);
  EXPECT_LT(share, 0.65);

  const fs::path out = testing::temp_dir("l1");
  const auto rep = exports::write_l1_files(wdb, out);
  EXPECT_EQ(rep.frames, st["frames"]["total"].get<int64_t>());
  const auto f = wdb.frames().front();
  const auto p = nlohmann::json::parse(std::ifstream(out / "l1_perception" / (f.sample_id + ".json")));
  ASSERT_FALSE(p["objects"].empty());
  const auto& o = p["objects"][0];
  for (const char* k : {"category", "category_raw", "visibility_source", "speed_mps", "yaw_rad", "position_description"})
    EXPECT_TRUE(o.contains(k)) << k;
  for (const char* k : {"local_x", "local_y", "distance_m"}) EXPECT_TRUE(o["ego_relative"].contains(k)) << k;
  EXPECT_TRUE(std::set<std::string>({"ego_only", "both", "infra_only", "unknown"}).count(o["visibility_source"]));
  EXPECT_EQ(p["provenance"]["rules_version"], "rules-v3");
  const auto m = nlohmann::json::parse(std::ifstream(out / "l1_motion_refined" / (f.sample_id + ".json")));
  const auto& r = m["objects_refined"][0];
  for (const char* k : {"object_index", "track_id", "motion_state_refined", "heading_refined", "smoothed_speed_mps",
                        "yaw_change_deg", "track_frames_in_window", "window_extent_sec"})
    EXPECT_TRUE(r.contains(k)) << k;
  // Every object's category is the public loader's word for its SPD class (rules-v2), the
  // classes that lower-casing would get wrong included; the statistics use the same words.
  std::set<std::string> raw;
  for (const auto& e : fs::directory_iterator(out / "l1_perception")) {
    const auto file = nlohmann::json::parse(std::ifstream(e.path()));
    for (const auto& obj : file["objects"]) {
      const std::string c = obj["category"], spd_class = obj["category_raw"];
      raw.insert(spd_class);
      EXPECT_TRUE(parse_category(c)) << c;
      EXPECT_EQ(c, category_name(public_category(spd_class))) << spd_class;
    }
  }
  for (const char* cls : {"TrafficCone", "Tricyclist", "Barrowlist"}) EXPECT_TRUE(raw.count(cls)) << cls;
  for (const auto& [cls, n] : st["objects"]["by_class_and_source"].items()) EXPECT_TRUE(parse_category(cls)) << cls;
  // Exporting again gives the same bytes.
  const fs::path out2 = testing::temp_dir("l1-again");
  exports::write_l1_files(wdb, out2);
  std::ifstream a(out / "l1_perception" / (f.sample_id + ".json")), c(out2 / "l1_perception" / (f.sample_id + ".json"));
  EXPECT_EQ(std::string(std::istreambuf_iterator<char>(a), {}), std::string(std::istreambuf_iterator<char>(c), {}));
}

}  // namespace
}  // namespace covlm
