// Hostile source trees: a small generated tree with one file corrupted per case (ids that would
// escape a folder or change a key, non-finite or absurd numbers, repeated timestamps). Each case
// must give a named problem at the right file and field; the build must refuse the tree (or,
// with problems allowed, leave exactly the affected frames out and say so), and a failing build
// must leave neither a schema-only database nor a good database's provenance rewritten.
#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <functional>
#include <cmath>
#include <limits>
#include <map>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <vector>

#include "builder/build.h"
#include "builder/keyframes.h"
#include "builder/spd/reader.h"
#include "builder/spd/validate.h"
#include "builder/spd/writer.h"
#include "db/work_db.h"
#include "tests/fixtures.h"

namespace covlm {
namespace {
namespace fs = std::filesystem;
using json = nlohmann::ordered_json;

synth::SynthOptions small_tree() {
  synth::SynthOptions o;
  o.seed = 15;
  o.sequences = 2;
  o.frames = 40;
  o.images = synth::ImageMode::None;
  o.actors_min = 6;
  o.actors_max = 10;
  return o;
}

fs::path pristine() { return testing::generated_tree("hostile-small", small_tree()) / "V2X-Seq-SPD"; }

// A fresh copy of the small tree.
fs::path copy_tree(const std::string& name) {
  const fs::path dst = testing::temp_dir("hostile-tree-" + name) / "V2X-Seq-SPD";
  fs::copy(pristine(), dst, fs::copy_options::recursive);
  return dst;
}

std::string slurp(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

void edit_json(const fs::path& p, const std::function<void(json&)>& edit) {
  json j = json::parse(slurp(p));
  edit(j);
  spd::write_text_file(p, j.dump());
}

// Replaces the first `from` in the file (for values nlohmann cannot hold, such as 1e308 written
// as text, or a byte string that is not UTF-8).
void edit_text(const fs::path& p, const std::string& from, const std::string& to) {
  std::string s = slurp(p);
  const size_t at = s.find(from);
  ASSERT_NE(at, std::string::npos) << from << " not in " << p;
  s.replace(at, from.size(), to);
  spd::write_text_file(p, s);
}

std::string describe(const std::vector<spd::Problem>& ps) {
  std::string out;
  for (const auto& p : ps) out += "  " + spd::to_string(p) + "\n";
  return out.empty() ? "  (none)\n" : out;
}

spd::Dataset read(const fs::path& root) {
  spd::ReadOptions o;
  o.threads = 2;
  return spd::read_dataset(root, o);
}

// Data of the pristine tree, for picking a frame to corrupt.
struct TreeFacts {
  std::string vehicle_frame;  // the first cooperative vehicle frame from the 4th record on
  std::string infra_frame;    // its roadside frame
  std::string label_file;     // its vehicle label file (label/lidar)
  std::string novatel_file, intrinsic_file;
  int64_t prev_timestamp = 0;  // the 3rd vehicle frame's pointcloud_timestamp
};

const TreeFacts& facts() {
  static const TreeFacts f = [] {
    TreeFacts t;
    const json v = json::parse(slurp(pristine() / "vehicle-side/data_info.json"));
    const json c = json::parse(slurp(pristine() / "cooperative/data_info.json"));
    std::map<std::string, std::string> pairs;
    for (const auto& r : c) pairs[r["vehicle_frame"]] = r["infrastructure_frame"];
    size_t k = 3;
    while (k < v.size() && !pairs.count(v[k]["frame_id"])) ++k;
    EXPECT_LT(k, v.size()) << "no cooperative vehicle frame";
    t.vehicle_frame = v[k]["frame_id"];
    t.infra_frame = pairs[t.vehicle_frame];
    t.label_file = "vehicle-side/" + v[k]["label_lidar_std_path"].get<std::string>();
    t.novatel_file = "vehicle-side/" + v[k]["calib_novatel_to_world_path"].get<std::string>();
    t.intrinsic_file = "vehicle-side/" + v[k]["calib_camera_intrinsic_path"].get<std::string>();
    t.prev_timestamp = std::stoll(v[2]["pointcloud_timestamp"].get<std::string>());
    return t;
  }();
  return f;
}

struct Case {
  std::string name;
  std::function<void(const fs::path&)> corrupt;
  std::string file;   // where the problem must be reported
  std::string field;  // its field, or a prefix of it ending in '*'
  std::string says;   // a part of the message
};

// `want`: a field, "*" (any), "*suffix" or "prefix*".
bool field_matches(const std::string& got, const std::string& want) {
  if (want == "*") return true;
  if (!want.empty() && want.front() == '*') {
    const std::string suffix = want.substr(1);
    return got.size() >= suffix.size() && got.compare(got.size() - suffix.size(), suffix.size(), suffix) == 0;
  }
  if (!want.empty() && want.back() == '*') return got.rfind(want.substr(0, want.size() - 1), 0) == 0;
  return got == want;
}

void set_vehicle_field(const fs::path& root, int record, const char* key, const json& value) {
  edit_json(root / "vehicle-side/data_info.json", [&](json& j) { j[record][key] = value; });
}

std::vector<Case> cases() {
  const TreeFacts& f = facts();
  const std::string vinfo = "vehicle-side/data_info.json", cinfo = "cooperative/data_info.json";
  std::vector<Case> v;
  const auto bad_frame_id = [&](const std::string& name, const std::string& id) {
    v.push_back({"frame id " + name, [id](const fs::path& r) { set_vehicle_field(r, 3, "frame_id", id); }, vinfo,
                 "[3].frame_id", "6 ASCII digits"});
  };
  bad_frame_id("escaping", "0/../../../../tmp/x");
  bad_frame_id("with a slash", "00/004");
  bad_frame_id("negative", "-00004");
  bad_frame_id("with a letter", "00000a");
  bad_frame_id("empty", "");
  bad_frame_id("30 digits", std::string(30, '1'));
  bad_frame_id("Arabic-Indic digits", "\xd9\xa0\xd9\xa0\xd9\xa0\xd9\xa0\xd9\xa0\xd9\xa4");
  v.push_back({"sequence id with a slash", [](const fs::path& r) { set_vehicle_field(r, 3, "sequence_id", "00/1"); },
               vinfo, "[3].sequence_id", "4 ASCII digits"});
  v.push_back({"cooperative vehicle_frame escaping",
               [=](const fs::path& r) {
                 edit_json(r / cinfo, [=](json& j) {
                   for (auto& rec : j)
                     if (rec["vehicle_frame"] == f.vehicle_frame) rec["vehicle_frame"] = "0/../../../../tmp/x";
                 });
               },
               cinfo, "*", "6 ASCII digits"});
  v.push_back({"identical timestamps",
               [=](const fs::path& r) { set_vehicle_field(r, 3, "pointcloud_timestamp", std::to_string(f.prev_timestamp)); },
               vinfo, "[3].pointcloud_timestamp", "strictly increase"});
  v.push_back({"zero timestamp", [](const fs::path& r) { set_vehicle_field(r, 3, "pointcloud_timestamp", "0"); }, vinfo,
               "[3].pointcloud_timestamp", "after 0"});
  v.push_back({"1e308 in a label",
               [=](const fs::path& r) {
                 edit_json(r / f.label_file, [](json& j) { j[0]["3d_location"]["x"] = 1.5; });
                 edit_text(r / f.label_file, "\"x\":1.5", "\"x\":1e308");
               },
               f.label_file, "[0].3d_location.x", "expected a number in"});
  v.push_back({"negative box size",
               [=](const fs::path& r) { edit_json(r / f.label_file, [](json& j) { j[0]["3d_dimensions"]["l"] = -4.0; }); },
               f.label_file, "[0].3d_dimensions.l", "expected a number in"});
  v.push_back({"track id escaping",
               [=](const fs::path& r) { edit_json(r / f.label_file, [](json& j) { j[0]["track_id"] = "../x"; }); },
               f.label_file, "[0].track_id", "track id"});
  v.push_back({"token with a slash",
               [=](const fs::path& r) { edit_json(r / f.label_file, [](json& j) { j[0]["token"] = "a/b"; }); },
               f.label_file, "[0].token", "token"});
  v.push_back({"1e308 in a calibration translation",
               [=](const fs::path& r) {
                 edit_json(r / f.novatel_file, [](json& j) { j["translation"][0] = json::array({1.5}); });
                 edit_text(r / f.novatel_file, "[1.5]", "[1e308]");
               },
               f.novatel_file, "translation*", "expected a number in"});
  v.push_back({"1e308 in a rotation",
               [=](const fs::path& r) {
                 edit_json(r / f.novatel_file, [](json& j) { j["rotation"][0][0] = 1.5; });
                 edit_text(r / f.novatel_file, "[[1.5", "[[1e308");
               },
               f.novatel_file, "rotation", "not orthonormal"});
  v.push_back({"1e308 in the intrinsics",
               [=](const fs::path& r) {
                 edit_json(r / f.intrinsic_file, [](json& j) { j["cam_K"][0] = 1.5; });
                 edit_text(r / f.intrinsic_file, "[1.5", "[1e308");
               },
               f.intrinsic_file, "cam_K[0]", "expected a number in"});
  v.push_back({"1e308 in system_error_offset",
               [=](const fs::path& r) {
                 edit_json(r / cinfo, [=](json& j) {
                   for (auto& rec : j)
                     if (rec["vehicle_frame"] == f.vehicle_frame) rec["system_error_offset"]["delta_x"] = 1.5;
                 });
                 edit_text(r / cinfo, "\"delta_x\":1.5", "\"delta_x\":1e308");
               },
               cinfo, "*system_error_offset.delta_x", "expected a number in"});

  // What an adversarial tester got through the reader unnoticed before.
  const std::string coop_file = "cooperative/label/" + f.vehicle_frame + ".json";
  const auto first_seen_by_vehicle = [](const json& j) {
    for (size_t i = 0; i < j.size(); ++i)
      if (j[i]["veh_token"] != "-1") return i;
    return j.size();
  };
  v.push_back({"two boxes of one track in a cooperative label",
               [=](const fs::path& r) {
                 edit_json(r / coop_file, [](json& j) {
                   json twin = j[0];
                   twin["token"] = "twin-token";
                   twin["veh_token"] = "-1";
                   twin["inf_token"] = "-1";
                   twin["3d_location"]["x"] = twin["3d_location"]["x"].get<double>() + 5.0;
                   j.push_back(twin);
                 });
               },
               coop_file, "*].track_id", "duplicate track_id"});
  v.push_back({"duplicate token in a label file",
               [=](const fs::path& r) {
                 edit_json(r / f.label_file, [](json& j) {
                   json twin = j[0];
                   twin["track_id"] = "999999";
                   j.push_back(twin);
                 });
               },
               f.label_file, "*].token", "duplicate token"});
  v.push_back({"cooperative side token matched twice",
               [=](const fs::path& r) {
                 edit_json(r / coop_file, [&](json& j) {
                   const size_t i = first_seen_by_vehicle(j);
                   json twin = j[i];
                   twin["token"] = "twin-token";
                   twin["track_id"] = "999998";
                   j.push_back(twin);
                 });
               },
               coop_file, "*].veh_token", "matched twice"});
  v.push_back({"cooperative veh_frame_id that disagrees with the file",
               [=](const fs::path& r) { edit_json(r / coop_file, [](json& j) { j[0]["veh_frame_id"] = "999999"; }); },
               coop_file, "[0].veh_frame_id", "the pair's vehicle frame"});
  v.push_back({"cooperative inf_frame_id that disagrees with the pair",
               [=](const fs::path& r) { edit_json(r / coop_file, [](json& j) { j[0]["inf_frame_id"] = "999999"; }); },
               coop_file, "[0].inf_frame_id", "the pair's infrastructure frame"});
  v.push_back({"dangling veh_token",
               [=](const fs::path& r) {
                 edit_json(r / coop_file, [&](json& j) { j[first_seen_by_vehicle(j)]["veh_token"] = "no-such-box"; });
               },
               coop_file, "*].veh_token", "dangling"});
  v.push_back({"cooperative timestamp that disagrees with data_info",
               [=](const fs::path& r) {
                 edit_json(r / coop_file, [](json& j) { j[0]["veh_pointcloud_timestamp"] = "1626155123000001"; });
               },
               coop_file, "[0].veh_pointcloud_timestamp", "the pointcloud_timestamp of vehicle frame"});
  v.push_back({"xmin greater than xmax",
               [=](const fs::path& r) {
                 edit_json(r / f.label_file, [](json& j) {
                   j[0]["2d_box"]["xmin"] = j[0]["2d_box"]["xmax"].get<double>() + 10.0;
                 });
               },
               f.label_file, "[0].2d_box.xmin", "greater than xmax"});
  v.push_back({"num_frames that disagrees with the sequence",
               [](const fs::path& r) { set_vehicle_field(r, 3, "num_frames", 7); }, vinfo, "[3].num_frames",
               "disagrees with start_frame_id"});
  v.push_back({"duplicate JSON key",
               [=](const fs::path& r) { edit_text(r / f.label_file, "\"token\":", "\"token\":\"x\",\"token\":"); },
               f.label_file, "[0].token", "duplicate key"});
  v.push_back({"newline in a data_info path",
               [](const fs::path& r) { set_vehicle_field(r, 3, "image_path", "image/x.jpg\n\n0 problems\n"); }, vinfo,
               "[3].image_path", "control character"});
  return v;
}

TEST(HostileTree, EveryCorruptionIsANamedProblemAtItsFileAndField) {
  const spd::Dataset good = read(pristine());
  ASSERT_TRUE(good.problems.empty()) << describe(good.problems);
  for (const Case& c : cases()) {
    SCOPED_TRACE(c.name);
    const fs::path root = copy_tree("case");
    c.corrupt(root);
    const spd::Dataset ds = read(root);
    bool found = false;
    for (const auto& p : ds.problems)
      found |= p.file == c.file && field_matches(p.field, c.field) && p.message.find(c.says) != std::string::npos;
    EXPECT_TRUE(found) << "expected " << c.file << " field '" << c.field << "' saying '" << c.says << "' in\n"
                       << describe(ds.problems);
    // Something in the tree is now marked, so a build allowing problems can leave it out.
    bool marked = false;
    for (const auto& f : ds.vehicle) marked |= f.has_problems;
    for (const auto& p : ds.coop) marked |= p.has_problems;
    EXPECT_TRUE(marked);
  }
}

TEST(HostileTree, IdsAreCheckedByShapeNotByConversion) {
  EXPECT_EQ(spd::frame_id_problem("000009"), "");
  EXPECT_EQ(spd::sequence_id_problem("0094"), "");
  for (const char* bad : {"", "9", "0000009", "00000a", "-00004", "00/004", "+00004", " 00004", "00004\n"})
    EXPECT_NE(spd::frame_id_problem(bad), "") << bad;
  // A message quotes the value with odd bytes escaped and long values cut.
  const std::string arabic = spd::frame_id_problem("\xd9\xa0\xd9\xa4");
  EXPECT_NE(arabic.find("\\xd9\\xa0"), std::string::npos) << arabic;
  const std::string longer = spd::frame_id_problem(std::string(300, '1'));
  EXPECT_NE(longer.find("(300 bytes)"), std::string::npos) << longer;
  EXPECT_EQ(spd::track_id_problem("-1", true), "");
  EXPECT_NE(spd::track_id_problem("-1", false), "");
  // Key-frame selection names a bad id instead of failing in std::stoll.
  try {
    select_key_frames({"000001", std::string(30, '9')});
    ADD_FAILURE() << "no error";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("6 ASCII digits"), std::string::npos) << e.what();
  }
}

TEST(HostileTree, ANaNRotationToleranceIsRefused) {
  spd::ReadOptions o;
  o.rotation_tolerance = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THROW(spd::read_dataset(pristine(), o), std::invalid_argument);
}

BuildOptions build_options(const fs::path& root, const fs::path& db) {
  BuildOptions o;
  o.spd_root = root;
  o.work_db = db;
  o.log = nullptr;
  o.threads = 2;
  return o;
}

TEST(HostileTree, AFailedBuildLeavesNoNewDatabaseAndAGoodOnesProvenanceAlone) {
  const fs::path bad = copy_tree("failing-build");
  set_vehicle_field(bad, 3, "frame_id", std::string(30, '1'));
  const fs::path dir = testing::temp_dir("hostile-failing-build");

  // A new database: the failed build leaves nothing behind.
  try {
    run_build(build_options(bad, dir / "new.db"));
    ADD_FAILURE() << "the build should fail";
  } catch (const std::runtime_error& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("vehicle-side/data_info.json: field '[3].frame_id'"), std::string::npos) << m;
    EXPECT_EQ(m.find("stoll"), std::string::npos) << m;
  }
  EXPECT_FALSE(fs::exists(dir / "new.db"));
  EXPECT_FALSE(fs::exists(dir / "new.db-wal"));

  // A good database: built from the pristine tree, then a failing build of the bad tree.
  run_build(build_options(pristine(), dir / "good.db"));
  std::map<std::string, std::string> before;
  {
    db::WorkDb w(dir / "good.db");
    before = w.all_meta();
  }
  EXPECT_THROW(run_build(build_options(bad, dir / "good.db")), std::runtime_error);
  db::WorkDb w(dir / "good.db");
  EXPECT_EQ(w.all_meta(), before);
  EXPECT_EQ(w.meta("reader_problems_allowed"), "false");
  EXPECT_FALSE(w.frames().empty());
}

TEST(HostileTree, AllowedProblemsLeaveTheAffectedFramesOutAndAreRecorded) {
  const fs::path bad = copy_tree("allowed");
  const TreeFacts& f = facts();
  // 1e308 in one label of one frame: that frame's pair is left out, the rest is built.
  edit_json(bad / f.label_file, [](json& j) { j[0]["3d_location"]["x"] = 1.5; });
  edit_text(bad / f.label_file, "\"x\":1.5", "\"x\":1e308");
  const fs::path db = testing::temp_dir("hostile-allowed") / "work.db";
  BuildOptions o = build_options(bad, db);
  o.allow_problems = true;
  const BuildReport r = run_build(o);
  EXPECT_EQ(r.problems.size(), 1u);
  EXPECT_EQ(r.excluded_pairs, std::vector<std::string>{f.vehicle_frame});
  EXPECT_EQ(r.excluded_vehicle_frames, 1);

  db::WorkDb w(db);
  EXPECT_EQ(w.meta("reader_problems_allowed"), "true");
  EXPECT_EQ(w.meta("reader_problems"), "1");
  EXPECT_EQ(nlohmann::json::parse(*w.meta("excluded_pairs")), nlohmann::json::array({f.vehicle_frame}));
  EXPECT_NE(w.meta("reader_problem_list")->find("3d_location.x"), std::string::npos);
  const auto frames = w.frames();
  ASSERT_FALSE(frames.empty());
  for (const auto& fr : frames) EXPECT_NE(fr.vehicle_frame, f.vehicle_frame);
  // Every stored number is finite (nothing was built from the bad box).
  db::Statement s(w.conn(), "SELECT COUNT(*) FROM objects WHERE abs(local_x) > 1e6 OR abs(distance_m) > 1e6");
  ASSERT_TRUE(s.step());
  EXPECT_EQ(s.int64(0), 0);
}

TEST(HostileTree, AnEscapingIdAllowedAsAProblemNeverReachesTheDatabase) {
  const fs::path bad = copy_tree("allowed-escape");
  const TreeFacts& f = facts();
  edit_json(bad / "cooperative/data_info.json", [&](json& j) {
    for (auto& rec : j)
      if (rec["vehicle_frame"] == f.vehicle_frame) rec["vehicle_frame"] = "0/../../../../tmp/x";
  });
  set_vehicle_field(bad, 1, "frame_id", "00/004");
  BuildOptions o = build_options(bad, testing::temp_dir("hostile-allowed-escape") / "work.db");
  o.allow_problems = true;
  const BuildReport r = run_build(o);
  EXPECT_NE(std::find(r.excluded_pairs.begin(), r.excluded_pairs.end(), "0/../../../../tmp/x"), r.excluded_pairs.end());
  db::WorkDb w(o.work_db);
  const auto frames = w.frames();
  ASSERT_FALSE(frames.empty());
  for (const auto& fr : frames) {
    EXPECT_EQ(spd::frame_id_problem(fr.vehicle_frame), "") << fr.sample_id;
    EXPECT_EQ(fr.sample_id.find('/'), std::string::npos) << fr.sample_id;
  }
}

TEST(HostileTree, NonFiniteDerivedValuesAreNeverStored) {
  db::WorkDb w(testing::temp_dir("hostile-nonfinite") / "work.db");
  FrameRecord f;
  f.sample_id = "train_000001";
  f.split = "train";
  f.sequence_id = "0000";
  f.vehicle_frame = "000001";
  w.replace_frames("0000", {f});
  PlanningTarget p;
  p.v0 = std::numeric_limits<double>::infinity();
  try {
    w.replace_plan(f.sample_id, p);
    ADD_FAILURE() << "stored an infinite v0";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("train_000001: plan field v0"), std::string::npos) << e.what();
  }
  PlanningTarget q;
  q.waypoints[2] = {std::nan(""), 1.0};
  EXPECT_THROW(w.replace_plan(f.sample_id, q), std::runtime_error);
  ObjectRecord o;
  o.speed_mps = std::numeric_limits<double>::infinity();
  EXPECT_THROW(w.replace_objects(f.sample_id, {o}), std::runtime_error);
  EXPECT_FALSE(w.plan(f.sample_id).has_value());
}

TEST(StageTable, NamesAndInvalidationFollowTheTable) {
  EXPECT_EQ(stage_names(), (std::vector<std::string>{"keyframes", "evidence", "planning", "cdqa", "drafts", "checks"}));
  EXPECT_EQ(stages_reading("evidence"), (std::vector<std::string>{"cdqa", "drafts", "checks"}));
  EXPECT_EQ(stages_reading("keyframes"),
            (std::vector<std::string>{"evidence", "planning", "cdqa", "drafts", "checks"}));
  EXPECT_TRUE(stages_reading("checks").empty());
  BuildOptions o = build_options(pristine(), testing::temp_dir("hostile-stage") / "work.db");
  o.stages = {"keyframes", "nonsense"};
  try {
    run_build(o);
    ADD_FAILURE() << "no error";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("keyframes, evidence, planning, cdqa, drafts, checks"), std::string::npos);
  }
}

}  // namespace
}  // namespace covlm
