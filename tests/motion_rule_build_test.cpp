// rules-v3's map rule for motion states through the whole build: against the generator's
// scripted behaviour, per sequence in the work database and the L1 files, and the fallback to
// the track rule for a tree without a map or with a broken one. Also that the generator's maps
// make the truth testable (parked rows and cones off the driving lanes, queues in them).
#include <gtest/gtest.h>

#include <fstream>
#include <map>
#include <set>
#include <string>

#include <nlohmann/json.hpp>

#include "builder/build.h"
#include "builder/layers/motion_map.h"
#include "builder/paths.h"
#include "builder/spd/lane_map.h"
#include "builder/spd/reader.h"
#include "builder/synth/truth.h"
#include "db/stats.h"
#include "db/work_db.h"
#include "exports/l1_files.h"
#include "tests/fixtures.h"

namespace covlm {
namespace {
namespace fs = std::filesystem;
using json = nlohmann::json;

synth::SynthOptions tree_options(uint64_t seed, int sequences, int frames) {
  synth::SynthOptions o;
  o.seed = seed;
  o.sequences = sequences;
  o.frames = frames;
  o.images = synth::ImageMode::None;
  return o;
}

BuildReport build(const fs::path& tree, const fs::path& db, const char* rules) {
  BuildOptions bo;
  bo.spd_root = tree / "V2X-Seq-SPD";
  bo.work_db = db;
  bo.rules_file = templates_dir() / rules;
  bo.stages = {"keyframes", "evidence"};
  bo.log = nullptr;
  return run_build(bo);
}

std::vector<db::TruthMotion> truth_motion(const fs::path& tree) {
  std::vector<db::TruthMotion> out;
  for (const auto& t : synth::load_truth(tree / "ground-truth").objects)
    out.push_back({t.vehicle_frame, t.token, t.behaviour, t.behaviour_stable && !t.near_track_end});
  return out;
}

// Every key-frame object's motion state, by (sample, object index).
std::map<std::pair<std::string, int>, MotionState> states(const fs::path& db_path) {
  db::WorkDb wdb(db_path);
  std::map<std::pair<std::string, int>, MotionState> out;
  for (const auto& f : wdb.frames())
    for (const auto& o : wdb.objects(f.sample_id)) out[{f.sample_id, o.object_index}] = o.motion;
  return out;
}

TEST(MotionRuleBuild, QueuesWaitAndParkedRowsStayParkedAsScripted) {
  const fs::path tree = testing::generated_tree("motion-rule", tree_options(7, 4, 180));
  const fs::path dir = testing::temp_dir("motion-rule-db");
  build(tree, dir / "v2.db", "rules-v2.json");
  const BuildReport rep = build(tree, dir / "v3.db", "rules-v3.json");
  EXPECT_TRUE(rep.map_problems.empty());

  db::WorkDb v2(dir / "v2.db"), v3(dir / "v3.db");
  for (const auto& m : v3.sequence_motion()) {
    EXPECT_EQ(m.rule, MotionRule::Map) << m.sequence_id << ": " << m.note;
    EXPECT_EQ(m.map_file.rfind("maps/", 0), 0u);
  }
  ASSERT_EQ(v3.sequence_motion().size(), 4u);
  for (const auto& m : v2.sequence_motion()) {
    EXPECT_EQ(m.rule, MotionRule::Track);
    EXPECT_EQ(m.note, "rules-v2 has no map rule (it came with rules-v3)");
  }

  const auto truth = truth_motion(tree);
  const json before = db::motion_confusion(v2, truth), after = db::motion_confusion(v3, truth);
  const auto figure = [](const json& t, const char* block, const char* state, const char* what) {
    return t[block]["per_state"][state][what].get<double>();
  };
  for (const char* block : {"all", "vehicles_and_riders"})
    std::printf("%s: parked precision %.1f%% -> %.1f%%, recall %.1f%% -> %.1f%%; stopped_at_signal recall %.1f%% -> %.1f%%\n",
                block, 100 * figure(before, block, "parked", "precision"), 100 * figure(after, block, "parked", "precision"),
                100 * figure(before, block, "parked", "recall"), 100 * figure(after, block, "parked", "recall"),
                100 * figure(before, block, "stopped_at_signal", "recall"),
                100 * figure(after, block, "stopped_at_signal", "recall"));
  // The track rule calls vehicles that wait for the whole of their track parked; the map rule
  // does not. What is left on this tree: cyclists stopped on the sidewalk (parked: outside every
  // lane), queues moving off inside the window, and pedestrians waiting at the kerb (never
  // queued, so the track rule decides them).
  EXPECT_LT(figure(before, "vehicles_and_riders", "stopped_at_signal", "recall"), 0.80);
  EXPECT_GE(figure(after, "vehicles_and_riders", "stopped_at_signal", "recall"), 0.93);
  EXPECT_LT(figure(before, "vehicles_and_riders", "parked", "precision"), 0.90);
  EXPECT_GE(figure(after, "vehicles_and_riders", "parked", "precision"), 0.97);
  EXPECT_GE(figure(after, "all", "parked", "precision"), 0.96);
  EXPECT_GE(figure(after, "all", "parked", "recall"), 0.99);

  // covlm stats prints the table beside the usual figures; a truth folder that is not one is a
  // usage error.
  int code = -1;
  const std::string out = testing::run_covlm("stats --work " + (dir / "v3.db").string() + " --truth " + tree.string(), &code);
  EXPECT_EQ(code, 0) << out;
  EXPECT_NE(out.find("motion rule            map 4 (sequences)"), std::string::npos) << out;
  EXPECT_NE(out.find("motion states against the scripted behaviour (sequences per motion rule: map 4)"), std::string::npos)
      << out;
  EXPECT_NE(out.find("vehicles_and_riders: "), std::string::npos) << out;
  testing::run_covlm("stats --work " + (dir / "v3.db").string() + " --truth " + (dir / "nowhere").string(), &code);
  EXPECT_EQ(code, 2);

  // The L1 motion files say which rule decided.
  const fs::path l1 = testing::temp_dir("motion-rule-l1");
  exports::write_l1_files(v3, l1);
  const auto f = v3.frames().front();
  const json j = json::parse(std::ifstream(l1 / "l1_motion_refined" / (f.sample_id + ".json")));
  EXPECT_EQ(j["motion_rule"], "map");
}

TEST(MotionRuleBuild, WithoutAMapOrWithABrokenOneTheTrackRuleDecides) {
  const fs::path tree = testing::generated_tree("motion-fallback", tree_options(5, 2, 60));
  const fs::path dir = testing::temp_dir("motion-fallback");
  build(tree, dir / "map.db", "rules-v3.json");
  const auto map_states = states(dir / "map.db");
  std::map<std::string, std::string> map_of;  // sequence -> its map file
  for (const auto& m : db::WorkDb(dir / "map.db").sequence_motion()) {
    EXPECT_EQ(m.rule, MotionRule::Map);
    map_of[m.sequence_id] = m.map_file;
  }
  ASSERT_EQ(map_of.size(), 2u);
  // Without the map only the map rule's own decisions change: queued back to parked.
  const auto only_queues_differ = [&](const fs::path& db_path, const std::set<std::string>& without_map) {
    db::WorkDb w(db_path);
    for (const auto& f : w.frames())
      for (const auto& o : w.objects(f.sample_id)) {
        const MotionState with = map_states.at({f.sample_id, o.object_index});
        if (!without_map.count(f.sequence_id) || with == o.motion) {
          EXPECT_EQ(o.motion, with) << f.sample_id << " " << o.object_index;
          continue;
        }
        EXPECT_EQ(with, MotionState::StoppedAtSignal) << f.sample_id << " " << o.object_index;
        EXPECT_EQ(o.motion, MotionState::Parked) << f.sample_id << " " << o.object_index;
      }
  };

  // No maps at all.
  const fs::path bare = dir / "bare";
  fs::copy(tree, bare, fs::copy_options::recursive);
  fs::remove_all(bare / "V2X-Seq-SPD" / "maps");
  const BuildReport r1 = build(bare, dir / "bare.db", "rules-v3.json");
  EXPECT_FALSE(r1.map_problems.empty());
  {
    db::WorkDb w(dir / "bare.db");
    for (const auto& m : w.sequence_motion()) {
      EXPECT_EQ(m.rule, MotionRule::Track);
      EXPECT_EQ(m.note, "map not used: " + m.map_file + ": missing (no map file for this intersection_loc)");
    }
    const std::string text = db::format_rule_layer_stats(db::rule_layer_stats(w));
    EXPECT_NE(text.find("motion rule            track 2 (sequences)"), std::string::npos) << text;
    EXPECT_NE(text.find("sequence(s): map not used: maps/"), std::string::npos) << text;
  }
  only_queues_differ(dir / "bare.db", {map_of.begin()->first, map_of.rbegin()->first});

  // A lane with a single right-boundary point in the first sequence's map.
  const std::string broken_seq = map_of.begin()->first, map_rel = map_of.begin()->second;
  const fs::path broken = dir / "broken";
  fs::copy(tree, broken, fs::copy_options::recursive);
  const fs::path map_file = broken / "V2X-Seq-SPD" / map_rel;
  json m = json::parse(std::ifstream(map_file));
  const std::string lane = m["LANE"].begin().key();
  m["LANE"][lane]["right_boundary"] = json::array({m["LANE"][lane]["right_boundary"][0]});
  std::ofstream(map_file) << m.dump();
  const BuildReport r2 = build(broken, dir / "broken.db", "rules-v3.json");
  ASSERT_EQ(r2.map_problems.size(), 1u);
  EXPECT_EQ(r2.map_problems[0], map_rel + ": field 'LANE." + lane + ".right_boundary': expected at least two points, found 1");
  std::set<std::string> fell_back;
  {
    db::WorkDb w(dir / "broken.db");
    for (const auto& s : w.sequence_motion()) {
      if (s.map_file != map_rel) {
        EXPECT_EQ(s.rule, MotionRule::Map) << s.sequence_id;
        continue;
      }
      fell_back.insert(s.sequence_id);
      EXPECT_EQ(s.rule, MotionRule::Track);
      EXPECT_NE(s.note.find(map_rel + ": field 'LANE." + lane + ".right_boundary'"), std::string::npos) << s.note;
    }
  }
  EXPECT_TRUE(fell_back.count(broken_seq));
  only_queues_differ(dir / "broken.db", fell_back);

  // Mending the map redoes the evidence of the sequences at that map, and only theirs.
  fs::copy_file(tree / "V2X-Seq-SPD" / map_rel, map_file, fs::copy_options::overwrite_existing);
  const BuildReport r3 = build(broken, dir / "broken.db", "rules-v3.json");
  EXPECT_EQ(r3.stages.at(0).sequences_run, 0);
  EXPECT_EQ(r3.stages.at(1).sequences_run, static_cast<int>(fell_back.size()));
  for (const auto& s : db::WorkDb(dir / "broken.db").sequence_motion()) EXPECT_EQ(s.rule, MotionRule::Map) << s.note;
  EXPECT_EQ(states(dir / "broken.db"), map_states);
}

// Truth rows in world coordinates: the true vehicle LiDAR pose of the row's frame applied to
// the true centre.
TEST(MotionRuleBuild, GeneratedMapsKeepParkedRowsOffTheLanesAndQueuesOnThem) {
  const fs::path tree = testing::generated_tree("motion-rule", tree_options(7, 4, 180));
  const spd::Dataset ds = spd::read_dataset(tree / "V2X-Seq-SPD", {});
  const synth::Truth truth = synth::load_truth(tree / "ground-truth");
  std::map<std::string, const synth::TruthEgo*> ego;
  for (const auto& e : truth.ego) ego[e.vehicle_frame] = &e;
  std::map<std::string, std::unique_ptr<spd::LaneIndex>> maps;
  const Eigen::AlignedBox2d everywhere(Eigen::Vector2d(-1e6, -1e6), Eigen::Vector2d(1e6, 1e6));
  const auto& queue_types = load_rules(templates_dir() / "rules-v3.json").evidence.motion.queue_lane_types;
  int parked = 0, queued = 0;
  for (const auto& t : truth.objects) {
    // Cones stand on the lane edge; the map rule leaves them parked.
    const bool is_parked = t.role == "parked" && t.type != spd::ObjectClass::TrafficCone;
    const bool is_queued = (t.role == "queue" || t.role == "late_stop" || t.role == "bus_stop") &&
                           t.behaviour == "stopped_at_signal";
    if (!is_parked && !is_queued) continue;
    const std::string& loc = ds.find_vehicle(t.vehicle_frame)->intersection_loc;
    auto& index = maps[loc];
    if (!index) {
      spd::LaneMap m = spd::read_lane_map(tree / "V2X-Seq-SPD" / "maps" / (loc + ".json"), loc, everywhere);
      ASSERT_TRUE(m.usable());
      index = std::make_unique<spd::LaneIndex>(std::move(m.lanes));
    }
    const synth::TruthEgo& e = *ego.at(t.vehicle_frame);
    const Eigen::Vector2d world(e.x + std::cos(e.yaw) * t.position.x() - std::sin(e.yaw) * t.position.y(),
                                e.y + std::sin(e.yaw) * t.position.x() + std::cos(e.yaw) * t.position.y());
    bool in_queue_lane = false;
    for (const auto* l : index->lanes_at(world))
      in_queue_lane |= std::find(queue_types.begin(), queue_types.end(), l->lane_type) != queue_types.end();
    EXPECT_EQ(in_queue_lane, is_queued) << t.role << " " << spd::class_name(t.type) << " at " << t.vehicle_frame;
    (is_parked ? parked : queued)++;
  }
  EXPECT_GT(parked, 100);
  EXPECT_GT(queued, 50);
}

}  // namespace
}  // namespace covlm
