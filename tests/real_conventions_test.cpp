// Real-shaped trees: `covlm synth --conventions real` writes every convention of the authors' own
// V2X-Seq-SPD files (one test per convention, named by it), the reader takes them with 0
// problems, the official label fixes round-trip, and such a tree builds through export.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <numbers>
#include <set>
#include <sstream>
#include <string>

#include <nlohmann/json.hpp>

#include "builder/layers/evidence.h"
#include "builder/layers/yaw_flip.h"
#include "builder/rules.h"
#include "builder/spd/label_fixes.h"
#include "builder/spd/reader.h"
#include "builder/spd/summary.h"
#include "builder/spd/transforms.h"
#include "builder/spd/writer.h"
#include "builder/synth/real_conventions.h"
#include "builder/util/sha256.h"
#include "db/work_db.h"
#include "tests/fixtures.h"

namespace covlm {
namespace {
namespace fs = std::filesystem;
using json = nlohmann::ordered_json;

fs::path real_tree() { return testing::generated_tree("real-shaped", testing::real_tree_options()) / "V2X-Seq-SPD"; }
// The same seed and scenes with the format spec's tidy shapes, to compare against.
fs::path tidy_tree() { return testing::generated_tree("release-tidy", testing::release_tree_options()) / "V2X-Seq-SPD"; }

json load(const fs::path& p) {
  std::ifstream in(p);
  return json::parse(in);
}

spd::Dataset read(const fs::path& root, const fs::path& fixes = {}) {
  spd::ReadOptions o;
  o.threads = 2;
  o.label_fixes = fixes;
  return spd::read_dataset(root, o);
}

const spd::Dataset& real() {
  static const spd::Dataset ds = read(real_tree());
  return ds;
}

std::string describe(const std::vector<spd::Problem>& ps) {
  std::string out;
  for (size_t i = 0; i < ps.size() && i < 20; ++i) out += "  " + spd::to_string(ps[i]) + "\n";
  return out;
}

// The first infrastructure record of the tree, raw.
json first_record(const char* side) { return load(real_tree() / side / "data_info.json")[0]; }

TEST(RealConventions, InspectsWithZeroProblems) {
  EXPECT_TRUE(real().problems.empty()) << describe(real().problems);
  EXPECT_GT(real().coop.size(), 100u);
}

TEST(RealConventions, Fact01_RoadsideProjectionIsAGeneral3x3) {
  const spd::Dataset& ds = real();
  const spd::Dataset tidy = read(tidy_tree());
  ASSERT_TRUE(tidy.problems.empty()) << describe(tidy.problems);
  const spd::Summary s = spd::summarize(ds);
  const double det = synth::kRealProjectionScaleX * synth::kRealProjectionScaleY;
  EXPECT_NEAR(s.infra_projection_det_min, det, 1e-6);
  EXPECT_NEAR(s.infra_projection_det_max, det, 1e-6);
  EXPECT_NE(spd::render_text(s).find("determinant 0.8300 to 0.8300"), std::string::npos) << spd::render_text(s);
  // Not orthonormal, yet every box projects to the pixels of the rigid calibration.
  const spd::InfraFrame& f = ds.infra[3];
  EXPECT_GT(geom::orthonormality_error(f.calib.virtuallidar_to_camera.A), 0.1);
  const spd::InfraFrame& g = tidy.infra[3];
  ASSERT_EQ(f.labels_virtuallidar.size(), g.labels_virtuallidar.size());
  for (size_t i = 0; i < g.labels_virtuallidar.size(); ++i) {
    const auto a = spd::project_to_image(f.calib.intrinsics, f.calib.virtuallidar_to_camera, g.labels_virtuallidar[i].center);
    const auto b = spd::project_to_image(g.calib.intrinsics, g.calib.virtuallidar_to_camera, g.labels_virtuallidar[i].center);
    ASSERT_EQ(a.has_value(), b.has_value());
    if (a) {
      EXPECT_LT((*a - *b).norm(), 1e-6);
    }
  }
  // Its general inverse undoes it.
  const geom::Affine3& T = f.calib.virtuallidar_to_camera;
  const Eigen::Vector3d p(12.0, -3.0, 1.5);
  EXPECT_LT((T.inverse() * (T * p) - p).norm(), 1e-9);
}

TEST(RealConventions, Fact02_RoadsideRecordsHaveValidFrameSplitsOnly) {
  const json inf = first_record("infrastructure-side"), veh = first_record("vehicle-side");
  EXPECT_TRUE(inf.contains("valid_frames_splits"));
  EXPECT_FALSE(inf.contains("start_frame_id"));
  EXPECT_FALSE(inf.contains("num_frames"));
  for (const char* k : {"start_frame_id", "end_frame_id", "num_frames"}) EXPECT_TRUE(veh.contains(k)) << k;
  EXPECT_FALSE(real().infra.front().valid_frames_splits.empty());
}

TEST(RealConventions, Fact03_VehicleIntrinsicsAreBareAndRoadsideOnesRosStyle) {
  const json v = load(real_tree() / "vehicle-side" / first_record("vehicle-side")["calib_camera_intrinsic_path"].get<std::string>());
  std::set<std::string> keys;
  for (const auto& [k, x] : v.items()) keys.insert(k);
  EXPECT_EQ(keys, (std::set<std::string>{"cam_D", "cam_K"}));
  const json r = load(real_tree() / "infrastructure-side" /
                      first_record("infrastructure-side")["calib_camera_intrinsic_path"].get<std::string>());
  for (const char* k : {"height", "width", "cam_K", "cam_D", "R", "P"}) EXPECT_TRUE(r.contains(k)) << k;
}

TEST(RealConventions, Fact04_IdsAndTimestampsAreStringsAndImagesLag) {
  const json veh = load(real_tree() / "vehicle-side/data_info.json");
  for (const auto& r : veh) {
    ASSERT_EQ(r["frame_id"].get<std::string>().size(), 6u);
    ASSERT_EQ(r["sequence_id"].get<std::string>().size(), 4u);
    ASSERT_EQ(r["pointcloud_timestamp"].get<std::string>().size(), 16u);
  }
  for (const auto& f : real().vehicle) {
    const int64_t lag = f.image_timestamp - f.pointcloud_timestamp;
    EXPECT_GE(lag, 58000);
    EXPECT_LE(lag, 133000);
  }
  const json coop = load(real_tree() / "cooperative/label" / (real().coop[0].vehicle_frame + ".json"));
  EXPECT_EQ(coop[0]["track_id"].get<std::string>().size(), 6u);
  EXPECT_TRUE(coop[0]["veh_pointcloud_timestamp"].is_string());
}

TEST(RealConventions, Fact05_FromSideMinusOneAndCooperativeTypes) {
  std::map<spd::FromSide, size_t> sides;
  size_t retyped = 0;
  for (const auto& p : real().coop) {
    const spd::VehicleFrame* vf = real().find_vehicle(p.vehicle_frame);
    for (const auto& l : p.labels) {
      ++sides[l.from_side];
      if (l.from_side == spd::FromSide::Veh) {
        EXPECT_EQ(l.inf_token, "-1");
      }
      if (l.from_side == spd::FromSide::Inf) {
        EXPECT_EQ(l.veh_track_id, "-1");
      }
      if (vf && l.veh_token != "-1")
        for (const auto& s : vf->labels_lidar)
          if (s.token == l.veh_token && s.type != l.type) ++retyped;
    }
  }
  EXPECT_GT(sides[spd::FromSide::Veh], 0u);
  EXPECT_GT(sides[spd::FromSide::Inf], 0u);
  EXPECT_GT(sides[spd::FromSide::Coop], 0u);
  EXPECT_GT(retyped, 0u) << "no cooperative type that differs from its vehicle box";
}

TEST(RealConventions, Fact06_BoxesPastTheEdgeAndCooperativeBoxesThatAreNotImageBoxes) {
  size_t past_edge = 0, wild = 0;
  const int width = testing::real_tree_options().width;
  for (const auto& f : real().vehicle)
    for (const auto& l : f.labels_lidar) past_edge += l.box2d.xmax > width ? 1 : 0;
  for (const auto& p : real().coop)
    for (const auto& l : p.labels) wild += l.from_side == spd::FromSide::Inf && l.box2d.ymin < -1e5 ? 1 : 0;
  EXPECT_GT(past_edge, 0u);
  EXPECT_GT(wild, 0u);
}

TEST(RealConventions, Fact07_AlphaIsNotNormalisedAndZeroOnTheRoadside) {
  bool above_pi = false;
  for (const auto& f : real().vehicle)
    for (const auto& l : f.labels_lidar) above_pi |= l.alpha > std::numbers::pi;
  EXPECT_TRUE(above_pi);
  for (const auto& f : real().infra)
    for (const auto& l : f.labels_virtuallidar) ASSERT_EQ(l.alpha, 0.0);
}

Track straight_track(double speed, const std::vector<int>& flipped_steps) {
  Track t;
  for (int i = 0; i <= 30; ++i) {
    const bool flip = std::find(flipped_steps.begin(), flipped_steps.end(), i) != flipped_steps.end();
    t.push_back({int64_t{i} * 100000, Eigen::Vector2d(speed * 0.1 * i, 0.0), flip ? 3.12 : -0.02});
  }
  return t;
}

TEST(RealConventions, Fact08_AYawFlipIsNotATurn) {
  const MotionRules r;
  // A car at 1 m/s whose box flips by 180 deg for the last three frames of the window.
  const Track flipped = straight_track(1.0, {27, 28, 29, 30});
  const MotionResult m = classify_motion(flipped, 1500000, r);
  EXPECT_NE(m.state, MotionState::Turning) << m.yaw_change_deg;
  EXPECT_LT(std::abs(m.yaw_change_deg), 5.0);
  EXPECT_EQ(yaw_change_without_flips({flipped.data() + 15, 16}).flips, 1);
  // A real turn (a quarter circle) stays a turn.
  Track turn;
  for (int i = 0; i <= 30; ++i) {
    const double a = 0.5 * std::numbers::pi * i / 30.0;
    turn.push_back({int64_t{i} * 100000, Eigen::Vector2d(10 * std::sin(a), 10 * (1 - std::cos(a))), a});
  }
  EXPECT_EQ(classify_motion(turn, 1500000, r).state, MotionState::Turning);
  // The generator flipped roadside-only boxes: each flipped track gets the motion state it has
  // without the flips.
  synth::RealConventionCounts counts;
  const spd::Dataset tidy = read(tidy_tree());
  spd::Dataset flippy = tidy;
  synth::apply_real_conventions(flippy, testing::real_tree_options(), &counts);
  ASSERT_GT(counts.yaw_flips, 0u);
  size_t compared = 0;
  for (const auto& p : flippy.coop) {
    const spd::CoopPair* q = tidy.find_coop(p.vehicle_frame);
    ASSERT_NE(q, nullptr);
    for (size_t i = 0; i < p.labels.size(); ++i) {
      if (std::abs(geom::wrap_angle(p.labels[i].yaw - q->labels[i].yaw)) < 3.0) continue;
      std::vector<const spd::CoopPair*> a, b;
      for (const auto& x : flippy.coop)
        if (x.vehicle_sequence == p.vehicle_sequence) a.push_back(&x);
      for (const auto& x : tidy.coop)
        if (x.vehicle_sequence == p.vehicle_sequence && flippy.find_coop(x.vehicle_frame)) b.push_back(&x);
      const SequenceTracks sa = build_tracks(flippy, a), sb = build_tracks(tidy, b);
      const Track& ta = sa.by_track.at(p.labels[i].track_id);
      const Track& tb = sb.by_track.at(p.labels[i].track_id);
      const int64_t t0 = flippy.find_vehicle(p.vehicle_frame)->pointcloud_timestamp;
      const MotionResult with = classify_motion(ta, t0, r), without = classify_motion(tb, t0, r);
      EXPECT_EQ(with.state, without.state) << p.vehicle_frame << " track " << p.labels[i].track_id;
      EXPECT_NEAR(with.yaw_change_deg, without.yaw_change_deg, 1.0);
      ++compared;
    }
  }
  EXPECT_EQ(compared, counts.yaw_flips);
}

TEST(RealConventions, Fact09_SystemErrorOffsetMixesFloatsAndIntZero) {
  const json c = load(real_tree() / "cooperative/data_info.json");
  bool int_zero = false, floats = false;
  for (const auto& r : c) {
    int_zero |= r["system_error_offset"]["delta_x"].is_number_integer();
    floats |= r["system_error_offset"]["delta_x"].is_number_float();
  }
  EXPECT_TRUE(int_zero);
  EXPECT_TRUE(floats);
}

TEST(RealConventions, Fact10_DuplicateTrackIdsKeepTheFirstAndAreCounted) {
  synth::RealConventionCounts counts;
  spd::Dataset copy = read(tidy_tree());
  synth::apply_real_conventions(copy, testing::real_tree_options(), &counts);
  ASSERT_GT(counts.duplicate_track_boxes, 0u);
  const spd::ReaderNote* note = nullptr;
  for (const auto& n : real().notes)
    if (n.what.find("duplicate track_id") != std::string::npos) note = &n;
  ASSERT_NE(note, nullptr);
  EXPECT_EQ(note->count, counts.duplicate_track_boxes);
  for (const auto& f : real().vehicle) {
    std::set<std::string> ids;
    for (const auto& l : f.labels_lidar) EXPECT_TRUE(ids.insert(l.track_id).second) << f.frame_id;
  }
  EXPECT_NE(spd::render_notes(real()).find("duplicate track_id"), std::string::npos);
}

// A fixes file for the real tree: delete a vehicle box, re-type and re-id a roadside box,
// delete a cooperative box, and one entry whose token is nowhere.
std::vector<spd::LabelFix> sample_fixes() {
  const spd::Dataset& ds = real();
  std::vector<spd::LabelFix> fx;
  fx.push_back({spd::FixSide::Vehicle, ds.vehicle[4].frame_id, ds.vehicle[4].labels_lidar[0].token, std::nullopt, ""});
  fx.push_back({spd::FixSide::Infra, ds.infra[4].frame_id, ds.infra[4].labels_virtuallidar[0].token,
                spd::ObjectClass::Pedestrian, "028323"});
  fx.push_back({spd::FixSide::Coop, ds.coop[7].vehicle_frame, ds.coop[7].labels.back().token, std::nullopt, ""});
  fx.push_back({spd::FixSide::Coop, ds.coop[7].vehicle_frame, "no-such-token", std::nullopt, ""});
  return fx;
}

TEST(RealConventions, Fact11_LabelFixesRoundTripTheUniV2XFormat) {
  const fs::path file = testing::temp_dir("label-fixes") / "update_label_info.json";
  const auto fixes = sample_fixes();
  spd::write_text_file(file, spd::label_fixes_json(fixes));
  const json j = load(file);
  ASSERT_TRUE(j["vehicle-side"].is_array());
  EXPECT_EQ(j["infrastructure-side"][0]["operation"], json::array({"Pedestrian", "028323"}));
  EXPECT_EQ(j["cooperative"][0]["operation"], json::array());

  std::vector<spd::Problem> problems;
  const spd::LabelFixes back = spd::load_label_fixes(file, problems);
  ASSERT_TRUE(problems.empty()) << describe(problems);
  ASSERT_EQ(back.fixes.size(), fixes.size());
  for (size_t i = 0; i < fixes.size(); ++i) {
    EXPECT_EQ(back.fixes[i].token, fixes[i].token);
    EXPECT_EQ(back.fixes[i].new_type, fixes[i].new_type);
  }

  const spd::Dataset fixed = read(real_tree(), file);
  EXPECT_TRUE(fixed.problems.empty()) << describe(fixed.problems);
  EXPECT_EQ(fixed.label_fixes.applied, 3u);
  EXPECT_EQ(fixed.label_fixes.not_found, 1u);
  EXPECT_EQ(fixed.label_fixes.sha256, sha256_file_hex(file));
  EXPECT_EQ(fixed.vehicle[4].labels_lidar.size() + 1, real().vehicle[4].labels_lidar.size());
  EXPECT_EQ(fixed.infra[4].labels_virtuallidar[0].type, spd::ObjectClass::Pedestrian);
  EXPECT_EQ(fixed.infra[4].labels_virtuallidar[0].track_id, "028323");
  EXPECT_EQ(fixed.coop[7].labels.size() + 1, real().coop[7].labels.size());

  // A bad entry names the file and the entry.
  spd::write_text_file(file, R"({"vehicle-side": [{"frame": "12", "token": "a", "operation": []}],
                                 "cooperative": [{"frame": "000001", "token": "a", "operation": ["Spaceship", "1"]}]})");
  problems.clear();
  spd::load_label_fixes(file, problems);
  ASSERT_EQ(problems.size(), 2u) << describe(problems);
  EXPECT_EQ(problems[0].field, "vehicle-side[0].frame");
  EXPECT_EQ(problems[1].field, "cooperative[0].operation");
}

TEST(RealConventions, Fact12_UnpairedFramesStayInTheTree) {
  std::set<std::string> paired;
  for (const auto& p : real().coop) paired.insert(p.vehicle_frame);
  size_t unpaired = 0;
  for (const auto& f : real().vehicle) unpaired += paired.count(f.frame_id) ? 0 : 1;
  EXPECT_GE(unpaired, 3u);  // one per sequence at least
}

TEST(RealConventions, Fact13_DimensionsAreReadByKeyInTheOrderLwh) {
  const json l = load(real_tree() / "vehicle-side" / first_record("vehicle-side")["label_lidar_std_path"].get<std::string>());
  ASSERT_FALSE(l.empty());
  EXPECT_EQ(l[0]["3d_dimensions"].begin().key(), "l");
  const spd::Dataset tidy = read(tidy_tree());
  EXPECT_EQ(real().vehicle[0].labels_lidar[0].l, tidy.vehicle[0].labels_lidar[0].l);
  EXPECT_EQ(real().vehicle[0].labels_lidar[0].h, tidy.vehicle[0].labels_lidar[0].h);
}

// A `veh` object next to a roadside box of another object: the 3 m match radius pairs them, so
// the L1 source view says `both` where the labels say `veh`.
TEST(RealConventions, AVehObjectNearAnotherRoadsideBoxIsCalledBoth) {
  spd::Dataset ds = read(tidy_tree());
  const Rules rules = load_rules(default_rules_path());
  for (auto& p : ds.coop) {
    spd::VehicleFrame* vf = &ds.vehicle[ds.vehicle_index.at(p.vehicle_frame)];
    auto it = ds.infra_index.find(p.infrastructure_frame);
    if (it == ds.infra_index.end()) continue;
    spd::InfraFrame& inf = ds.infra[it->second];
    for (size_t i = 0; i < p.labels.size(); ++i) {
      if (p.labels[i].from_side != spd::FromSide::Veh) continue;
      // Another object's roadside box 2 m from it.
      const geom::Rigid3 i2v = spd::infra_lidar_to_vehicle_lidar(inf.calib, vf->calib, p.system_error_offset);
      spd::Label other = inf.labels_virtuallidar.empty() ? spd::Label{} : inf.labels_virtuallidar[0];
      other.token = "another-object";
      other.track_id = "999999";
      other.center = i2v.inverse() * (p.labels[i].center + Eigen::Vector3d(2.0, 0.0, 0.0));
      inf.labels_virtuallidar.push_back(other);
      const SequenceTracks tracks = build_tracks(ds, {&p});
      const auto records = build_frame_evidence(ds, p, tracks, {}, rules);
      EXPECT_EQ(records[i].from_side, "veh");
      EXPECT_EQ(records[i].source, SourceView::Both);
      EXPECT_NEAR(records[i].infra_match_m, 2.0, 1e-6);
      return;
    }
  }
  FAIL() << "no veh object with a roadside frame";
}

TEST(RealConventions, BuildsThroughExportWithLabelFixesAndStatsCompareFromSide) {
  const fs::path dir = testing::temp_dir("real-build");
  const fs::path fixes = dir / "update_label_info.json";
  spd::write_text_file(fixes, spd::label_fixes_json(sample_fixes()));
  const std::string db = "'" + (dir / "work.db").string() + "'";
  int rc = 0;
  std::string out = testing::run_covlm("inspect --spd '" + real_tree().string() + "' --label-fixes '" + fixes.string() + "'", &rc);
  EXPECT_EQ(rc, 0) << out;
  EXPECT_NE(out.find("3 applied, 1 not found"), std::string::npos) << out;
  EXPECT_NE(out.find("\n0 problems\n"), std::string::npos) << out;
  out = testing::run_covlm("build --spd '" + real_tree().string() + "' --work " + db + " --label-fixes '" +
                               fixes.string() + "' --drafter offline",
                           &rc);
  ASSERT_EQ(rc, 0) << out;
  EXPECT_NE(out.find("3 applied, 1 not found"), std::string::npos) << out;
  {
    db::WorkDb w(dir / "work.db");
    EXPECT_EQ(w.meta("label_fixes_sha256").value_or(""), sha256_file_hex(fixes));
    EXPECT_EQ(w.meta("label_fixes_applied").value_or(""), "3");
    EXPECT_EQ(w.meta("label_fixes_not_found").value_or(""), "1");
    EXPECT_NE(w.meta("reader_notes").value_or("").find("duplicate track_id"), std::string::npos);
  }
  out = testing::run_covlm("stats --work " + db, &rc);
  ASSERT_EQ(rc, 0) << out;
  EXPECT_NE(out.find("source view vs from_side"), std::string::npos) << out;
  EXPECT_NE(out.find("coop / both"), std::string::npos) << out;
  out = testing::run_covlm("export --work " + db + " --include-pending --out '" + (dir / "release").string() + "'", &rc);
  ASSERT_EQ(rc, 0) << out;
  EXPECT_TRUE(fs::exists(dir / "release/index.jsonl"));
}

TEST(RealConventions, TerminalOutputEscapesControlCharacters) {
  const fs::path root = testing::temp_dir("real-escape") / "V2X-Seq-SPD";
  fs::copy(tidy_tree(), root, fs::copy_options::recursive);
  json v = load(root / "vehicle-side/data_info.json");
  v[2]["image_path"] = "image/x.jpg\n\n0 problems\n\x1b[2J";
  spd::write_text_file(root / "vehicle-side/data_info.json", v.dump());
  int rc = 0;
  const std::string out = testing::run_covlm("inspect --spd '" + root.string() + "'", &rc);
  EXPECT_EQ(rc, 1) << out;
  EXPECT_EQ(out.find("\n0 problems"), std::string::npos) << out;
  EXPECT_EQ(out.find('\x1b'), std::string::npos);
  EXPECT_NE(out.find("\\x0a\\x0a0 problems\\x0a\\x1b[2J"), std::string::npos) << out;
}

}  // namespace
}  // namespace covlm
