// The synthetic generator (builder/synth): determinism, the on-disk layout, label geometry, the
// ground truth, the roadside-only share, the scripted commands and the atomic output.
#include <gtest/gtest.h>

#include <sys/wait.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <map>
#include <optional>
#include <regex>
#include <set>
#include <sstream>
#include <string>

#include <nlohmann/json.hpp>

#include "covlm/test_paths.h"
#include "builder/spd/reader.h"
#include "builder/spd/transforms.h"
#include "builder/synth/generate.h"
#include "builder/util/rng.h"
#include "builder/synth/tree.h"
#include "builder/synth/truth.h"
#include "tests/fixtures.h"

namespace covlm::synth {
namespace {
namespace fs = std::filesystem;
using json = nlohmann::json;

// Two short sequences with small images at every frame: the layout and determinism trees.
SynthOptions small_options(uint64_t seed = 3) {
  SynthOptions o;
  o.seed = seed;
  o.sequences = 2;
  o.frames = 60;
  o.width = 320;
  o.height = 180;
  o.images = ImageMode::All;
  return o;
}

// Four full-length sequences without images: the statistics.
SynthOptions medium_options() {
  SynthOptions o;
  o.seed = 21;
  o.sequences = 4;
  o.frames = 180;
  o.images = ImageMode::None;
  return o;
}

const GeneratedData& medium() {
  static const GeneratedData g = generate_dataset(medium_options());
  return g;
}

std::string read_file(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

json read_json(const fs::path& p) { return json::parse(read_file(p)); }

// Every file under root, by relative path, with its bytes.
std::map<std::string, std::string> tree_files(const fs::path& root) {
  std::map<std::string, std::string> out;
  for (const auto& e : fs::recursive_directory_iterator(root))
    if (e.is_regular_file()) out[fs::relative(e.path(), root).string()] = read_file(e.path());
  return out;
}

bool inside(const spd::Box2D& b, const Eigen::Vector2d& p) {
  return p.x() >= b.xmin && p.x() <= b.xmax && p.y() >= b.ymin && p.y() <= b.ymax;
}

const std::regex kUuid("^[0-9a-f]{8}-[0-9a-f]{4}-4[0-9a-f]{3}-[89ab][0-9a-f]{3}-[0-9a-f]{12}$");
const std::regex kSixDigits("^[0-9]{6}$");

// ---- RNG ------------------------------------------------------------------------------------

TEST(SynthRng, DeterministicAndWellSpread) {
  Rng a(42), b(42), c(43);
  double sum = 0, sq = 0;
  constexpr int kN = 20000;
  for (int i = 0; i < kN; ++i) {
    const uint64_t x = a.next();
    EXPECT_EQ(x, b.next());
    (void)c.next();
    const double n = a.normal();
    (void)b.normal();
    sum += n;
    sq += n * n;
  }
  EXPECT_NE(Rng(42).next(), Rng(43).next());
  EXPECT_NEAR(sum / kN, 0.0, 0.03);
  EXPECT_NEAR(sq / kN, 1.0, 0.05);
  Rng r(7);
  for (int i = 0; i < 1000; ++i) {
    const double u = r.uniform(2.0, 3.0);
    EXPECT_GE(u, 2.0);
    EXPECT_LT(u, 3.0);
    const int k = r.uniform_int(-2, 2);
    EXPECT_GE(k, -2);
    EXPECT_LE(k, 2);
  }
  EXPECT_TRUE(std::regex_match(r.uuid(), kUuid));
  EXPECT_NE(seed_of({1, 2}), seed_of({2, 1}));
}

// ---- determinism -------------------------------------------------------------------------

TEST(SynthDeterminism, SameSeedGivesTheSameBytesWhateverTheThreads) {
  SynthOptions one = small_options();
  one.threads = 1;
  SynthOptions two = small_options();
  two.threads = 2;
  const auto a = tree_files(testing::generated_tree("small-t1", one));
  const auto b = tree_files(testing::generated_tree("small-t2", two));
  ASSERT_GT(a.size(), 1000u);
  EXPECT_TRUE(a.count("V2X-Seq-SPD/vehicle-side/image/000000.jpg"));
  EXPECT_TRUE(a.count("ground-truth/objects.jsonl"));
  ASSERT_EQ(a.size(), b.size());
  for (const auto& [path, bytes] : a) {
    auto it = b.find(path);
    ASSERT_NE(it, b.end()) << path;
    EXPECT_TRUE(it->second == bytes) << path << " differs";
  }
}

TEST(SynthDeterminism, DifferentSeedDiffers) {
  const auto a = tree_files(testing::generated_tree("small-t1", [] {
    SynthOptions o = small_options();
    o.threads = 1;
    return o;
  }()));
  const auto c = tree_files(testing::generated_tree("small-seed4", small_options(4)));
  const std::string f = "V2X-Seq-SPD/cooperative/label/000030.json";
  ASSERT_TRUE(a.count(f) && c.count(f));
  EXPECT_NE(a.at(f), c.at(f));
  EXPECT_NE(a.at("ground-truth/ego.jsonl"), c.at("ground-truth/ego.jsonl"));
}

// ---- layout ------------------------------------------------------------------------------

fs::path small_tree() { return testing::generated_tree("small-t2", [] {
  SynthOptions o = small_options();
  o.threads = 2;
  return o;
}()); }

TEST(SynthLayout, EveryFileTheDataInfoListsExists) {
  const fs::path spd = small_tree() / "V2X-Seq-SPD";
  const json veh = read_json(spd / "vehicle-side/data_info.json");
  const json inf = read_json(spd / "infrastructure-side/data_info.json");
  const json coop = read_json(spd / "cooperative/data_info.json");
  ASSERT_FALSE(veh.empty());
  ASSERT_FALSE(inf.empty());
  ASSERT_FALSE(coop.empty());
  std::set<std::string> locs;
  for (const auto& f : veh) {
    for (const char* k : {"image_path", "pointcloud_path", "calib_camera_intrinsic_path", "calib_lidar_to_camera_path",
                          "calib_lidar_to_novatel_path", "calib_novatel_to_world_path", "label_camera_std_path",
                          "label_lidar_std_path"}) {
      const std::string rel = f.at(k).get<std::string>();
      EXPECT_TRUE(fs::exists(spd / "vehicle-side" / rel)) << rel;
      EXPECT_NE(rel.find(f.at("frame_id").get<std::string>()), std::string::npos) << rel;
    }
    EXPECT_EQ(f.at("image_path"), "image/" + f.at("frame_id").get<std::string>() + ".jpg");
    EXPECT_EQ(f.at("calib_lidar_to_novatel_path"),
              "calib/lidar_to_novatel/" + f.at("frame_id").get<std::string>() + ".json");
    locs.insert(f.at("intersection_loc").get<std::string>());
  }
  for (const auto& f : inf) {
    for (const char* k : {"image_path", "pointcloud_path", "calib_camera_intrinsic_path",
                          "calib_virtuallidar_to_camera_path", "calib_virtuallidar_to_world_path",
                          "label_camera_std_path", "label_lidar_std_path"})
      EXPECT_TRUE(fs::exists(spd / "infrastructure-side" / f.at(k).get<std::string>())) << f.at(k);
    EXPECT_EQ(f.at("label_lidar_std_path"), "label/virtuallidar/" + f.at("frame_id").get<std::string>() + ".json");
    locs.insert(f.at("intersection_loc").get<std::string>());
  }
  for (const auto& p : coop)
    EXPECT_TRUE(fs::exists(spd / "cooperative/label" / (p.at("vehicle_frame").get<std::string>() + ".json")));
  EXPECT_EQ(locs.size(), 2u);
  for (const auto& l : locs) {
    EXPECT_TRUE(std::regex_match(l, std::regex("^yizhuang(06|08|09|10|13|16)$"))) << l;
    const json map = read_json(spd / "maps" / (l + ".json"));
    for (const char* k : {"LANE", "JUNCTION", "CROSSWALK"}) EXPECT_FALSE(map.at(k).empty()) << k;
  }
  // The ground truth lives beside the tree, never inside it.
  EXPECT_TRUE(fs::exists(small_tree() / "ground-truth/manifest.json"));
  EXPECT_FALSE(fs::exists(spd / "ground-truth"));
}

TEST(SynthLayout, IdsTimestampsAndPairs) {
  const fs::path spd = small_tree() / "V2X-Seq-SPD";
  const json veh = read_json(spd / "vehicle-side/data_info.json");
  const json inf = read_json(spd / "infrastructure-side/data_info.json");
  const json coop = read_json(spd / "cooperative/data_info.json");
  const auto ts = [](const json& v) {
    const std::string s = v.get<std::string>();
    EXPECT_EQ(s.size(), 16u) << s;
    return std::stoll(s);
  };
  std::map<std::string, std::pair<long long, long long>> span;  // sequence -> first, last pc time
  std::map<std::string, long long> veh_ts, inf_ts;
  std::map<std::string, std::string> veh_seq, inf_seq;
  int expect_id = 0;
  long long prev_ts = 0;
  std::string prev_seq;
  for (const auto& f : veh) {
    const std::string id = f.at("frame_id");
    ASSERT_TRUE(std::regex_match(id, kSixDigits)) << id;
    EXPECT_EQ(std::stoi(id), expect_id++) << "vehicle ids run contiguously";
    const std::string seq = f.at("sequence_id");
    EXPECT_TRUE(std::regex_match(seq, std::regex("^[0-9]{4}$")));
    const long long pc = ts(f.at("pointcloud_timestamp")), img = ts(f.at("image_timestamp"));
    EXPECT_GE(img - pc, 60000);
    EXPECT_LE(img - pc, 90000);
    if (seq == prev_seq) {
      EXPECT_GE(pc - prev_ts, 94000);
      EXPECT_LE(pc - prev_ts, 106000);
    } else if (!prev_seq.empty()) {
      EXPECT_LT(prev_seq, seq);
      EXPECT_GT(pc, prev_ts + 1000000) << "sequences on disjoint time ranges";
    }
    EXPECT_TRUE(f.at("num_frames").is_number_integer());
    EXPECT_EQ(f.at("num_frames").get<int>(), 60);
    EXPECT_EQ(f.at("intersection_loc").get<std::string>().substr(0, 8), "yizhuang");
    prev_ts = pc;
    prev_seq = seq;
    veh_ts[id] = pc;
    veh_seq[id] = seq;
  }
  EXPECT_EQ(veh.front().at("start_frame_id"), "000000");
  EXPECT_EQ(veh.front().at("end_frame_id"), "000059");
  int prev_inf = -1;
  for (const auto& f : inf) {
    const std::string id = f.at("frame_id");
    ASSERT_TRUE(std::regex_match(id, kSixDigits));
    EXPECT_GT(std::stoi(id), prev_inf) << "infrastructure ids increase (with gaps)";
    prev_inf = std::stoi(id);
    inf_ts[id] = ts(f.at("pointcloud_timestamp"));
    inf_seq[id] = f.at("sequence_id");
    ASSERT_FALSE(f.at("valid_frames_splits").empty());
    for (const char* k : {"camera_ip", "camera_id", "lidar_id"}) EXPECT_FALSE(f.at(k).get<std::string>().empty());
  }
  EXPECT_EQ(inf.front().at("frame_id"), "000000");
  // Pairs: the same sequence, within 50 ms, each vehicle frame at most once.
  std::set<std::string> seen;
  for (const auto& p : coop) {
    const std::string v = p.at("vehicle_frame"), i = p.at("infrastructure_frame");
    EXPECT_TRUE(seen.insert(v).second);
    EXPECT_EQ(veh_seq.at(v), p.at("vehicle_sequence"));
    EXPECT_EQ(inf_seq.at(i), p.at("infrastructure_sequence"));
    EXPECT_EQ(p.at("vehicle_sequence"), p.at("infrastructure_sequence"));
    EXPECT_LE(std::llabs(veh_ts.at(v) - inf_ts.at(i)), 50000);
    EXPECT_TRUE(p.at("system_error_offset").at("delta_x").is_number_float());
  }
  const double paired = static_cast<double>(coop.size()) / static_cast<double>(veh.size());
  EXPECT_GT(paired, 0.6);
  EXPECT_LT(paired, 1.0);
}

TEST(SynthLayout, TwoSequencesCoverTrainAndVal) {
  const json m = read_json(small_tree() / "ground-truth/manifest.json");
  std::set<std::string> splits, ids;
  for (const auto& s : m.at("sequences")) {
    splits.insert(s.at("split").get<std::string>());
    ids.insert(s.at("sequence_id").get<std::string>());
  }
  EXPECT_EQ(splits, (std::set<std::string>{"train", "val"}));
  EXPECT_EQ(ids, (std::set<std::string>{"0000", "0003"}));
  const auto all = choose_sequence_ids(default_split_file(), 95);
  ASSERT_EQ(all.size(), 95u);
  EXPECT_EQ(all.front(), "0000");
  EXPECT_EQ(all.back(), "0094");
}

TEST(SynthLayout, CalibrationIsRigidAndConstantPerRig) {
  const fs::path spd = small_tree() / "V2X-Seq-SPD";
  const json veh = read_json(spd / "vehicle-side/data_info.json");
  const json inf = read_json(spd / "infrastructure-side/data_info.json");
  const auto rot = [](const json& j) {
    Eigen::Matrix3d R;
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) R(r, c) = j.at("rotation").at(r).at(c).get<double>();
    return R;
  };
  std::string l2c0, k0;
  for (const auto& f : veh) {
    const json l2n = read_json(spd / "vehicle-side" / f.at("calib_lidar_to_novatel_path").get<std::string>());
    ASSERT_TRUE(l2n.contains("transform"));
    EXPECT_LT(geom::orthonormality_error(rot(l2n.at("transform"))), 1e-12);
    const json n2w = read_json(spd / "vehicle-side" / f.at("calib_novatel_to_world_path").get<std::string>());
    EXPECT_LT(geom::orthonormality_error(rot(n2w)), 1e-12);
    EXPECT_EQ(n2w.at("translation").size(), 3u);
    EXPECT_EQ(n2w.at("translation").at(0).size(), 1u);
    const std::string l2c = read_file(spd / "vehicle-side" / f.at("calib_lidar_to_camera_path").get<std::string>());
    EXPECT_LT(geom::orthonormality_error(rot(json::parse(l2c))), 1e-12);
    const std::string k = read_file(spd / "vehicle-side" / f.at("calib_camera_intrinsic_path").get<std::string>());
    if (l2c0.empty()) {
      l2c0 = l2c;
      k0 = k;
      const json kj = json::parse(k);
      EXPECT_NEAR(kj.at("cam_K").at(0).get<double>(), 2000.0 * 320 / 1920, 1e-9);
      EXPECT_EQ(kj.at("cam_D").size(), 5u);
    }
    EXPECT_EQ(l2c, l2c0) << "lidar_to_camera is constant";
    EXPECT_EQ(k, k0) << "intrinsics are constant";
  }
  std::map<std::string, std::string> v2w;
  for (const auto& f : inf) {
    const std::string w = read_file(spd / "infrastructure-side" / f.at("calib_virtuallidar_to_world_path").get<std::string>());
    EXPECT_LT(geom::orthonormality_error(rot(json::parse(w))), 1e-12);
    auto [it, fresh] = v2w.emplace(f.at("intersection_loc").get<std::string>(), w);
    if (!fresh) {
      EXPECT_EQ(it->second, w) << "virtuallidar_to_world is constant per intersection";
    }
  }
}

// ---- labels ------------------------------------------------------------------------------

TEST(SynthLabels, EveryLabelsProjectedCentreLiesInsideIts2dBox) {
  const GeneratedData& g = medium();
  size_t n = 0;
  const auto check = [&](const spd::Intrinsics& k, const geom::Affine3& l2c, const spd::Label& l, const char* what) {
    const auto px = spd::project_to_image(k, l2c, l.center);
    ASSERT_TRUE(px.has_value()) << what;
    EXPECT_TRUE(inside(l.box2d, *px)) << what << " " << l.token;
    EXPECT_TRUE(std::regex_match(l.token, kUuid)) << l.token;
    EXPECT_TRUE(std::regex_match(l.track_id, kSixDigits)) << l.track_id;
    EXPECT_GE(l.occluded_state, 0);
    EXPECT_LE(l.occluded_state, 2);
    EXPECT_GE(l.truncated_state, 0);
    EXPECT_LE(l.truncated_state, 2);
    EXPECT_GT(l.box2d.xmax, l.box2d.xmin);
    ++n;
  };
  for (const auto& f : g.dataset.vehicle) {
    for (const auto& l : f.labels_lidar) check(f.calib.intrinsics, f.calib.lidar_to_camera, l, "vehicle lidar");
    for (const auto& l : f.labels_camera) check(f.calib.intrinsics, f.calib.lidar_to_camera, l, "vehicle camera");
    EXPECT_EQ(f.labels_lidar.size(), f.labels_camera.size());
  }
  for (const auto& f : g.dataset.infra) {
    for (const auto& l : f.labels_virtuallidar) check(f.calib.intrinsics, f.calib.virtuallidar_to_camera, l, "infra");
    for (const auto& l : f.labels_camera) check(f.calib.intrinsics, f.calib.virtuallidar_to_camera, l, "infra camera");
  }
  for (const auto& p : g.dataset.coop) {
    const auto& v = *g.dataset.find_vehicle(p.vehicle_frame);
    std::set<std::string> tracks;
    for (const auto& l : p.labels) {
      EXPECT_TRUE(tracks.insert(l.track_id).second) << "one box per track and frame";
      EXPECT_NE(l.track_id, l.veh_track_id);
      EXPECT_NE(l.track_id, l.inf_track_id);
      EXPECT_EQ(l.veh_frame_id, p.vehicle_frame);
      EXPECT_EQ(l.inf_frame_id, p.infrastructure_frame);
      EXPECT_EQ(l.from_side == spd::FromSide::Inf, l.veh_track_id == "-1");
      EXPECT_EQ(l.from_side == spd::FromSide::Veh, l.inf_track_id == "-1");
      EXPECT_EQ(l.token, l.from_side == spd::FromSide::Inf ? l.inf_token : l.veh_token);
      if (l.box2d.xmax > l.box2d.xmin) check(v.calib.intrinsics, v.calib.lidar_to_camera, l, "coop");
    }
  }
  EXPECT_GT(n, 20000u);
}

// ---- ground truth ------------------------------------------------------------------------

TEST(SynthTruth, CooperativeFromSideAgreesWithTrueVisibility) {
  const GeneratedData& g = medium();
  std::map<std::pair<std::string, std::string>, const TruthObject*> by_token;
  std::map<std::pair<std::string, std::string>, const TruthObject*> by_track;
  for (const auto& t : g.truth.objects) {
    by_track[{t.vehicle_frame, t.track_id}] = &t;
    if (t.labelled) by_token[{t.vehicle_frame, t.token}] = &t;
    EXPECT_EQ(t.labelled, t.visible_ego || t.visible_infra);
    EXPECT_EQ(t.labelled, !t.token.empty());
  }
  size_t labels = 0;
  for (const auto& p : g.dataset.coop)
    for (const auto& l : p.labels) {
      ++labels;
      auto it = by_token.find({p.vehicle_frame, l.token});
      ASSERT_NE(it, by_token.end()) << p.vehicle_frame << " " << l.token;
      const TruthObject& t = *it->second;
      EXPECT_EQ(t.track_id, l.track_id);
      const spd::FromSide want = t.visible_ego && t.visible_infra ? spd::FromSide::Coop
                                 : t.visible_ego                   ? spd::FromSide::Veh
                                                                   : spd::FromSide::Inf;
      EXPECT_EQ(l.from_side, want);
      EXPECT_LT((t.position - l.center).norm(), 1.5) << "the label is the true box plus noise";
      EXPECT_EQ(spd::class_name(t.type), spd::class_name(l.type));
    }
  EXPECT_EQ(labels, by_token.size());
  // Every class and every scripted behaviour occurs among the labelled objects.
  std::set<std::string> classes, behaviours;
  for (const auto& t : g.truth.objects)
    if (t.labelled) {
      classes.insert(std::string(spd::class_name(t.type)));
      behaviours.insert(t.behaviour);
    }
  EXPECT_EQ(classes.size(), 10u);
  for (const auto& seq : g.truth.manifest.at("sequences"))
    EXPECT_EQ(seq.at("actor_classes").size(), 10u) << "every class in every sequence";
  EXPECT_EQ(behaviours, (std::set<std::string>{"parked", "stopped_at_signal", "going_straight", "moving_slowly", "turning"}));
}

TEST(SynthTruth, LoaderReadsWhatWasWritten) {
  const fs::path tree = small_tree();
  const Truth t = load_truth(tree / "ground-truth");
  const GeneratedData g = generate_dataset([] {
    SynthOptions o = small_options();
    o.threads = 2;
    return o;
  }());
  ASSERT_EQ(t.ego.size(), g.truth.ego.size());
  ASSERT_EQ(t.objects.size(), g.truth.objects.size());
  for (size_t i = 0; i < t.ego.size(); ++i)
    EXPECT_EQ(ego_to_json(t.ego[i]).dump(), ego_to_json(g.truth.ego[i]).dump());
  for (size_t i = 0; i < t.objects.size(); ++i)
    EXPECT_EQ(object_to_json(t.objects[i]).dump(), object_to_json(g.truth.objects[i]).dump());
  EXPECT_EQ(t.manifest.at("seed").get<uint64_t>(), 3u);
  EXPECT_EQ(t.manifest.at("generator_version"), kGeneratorVersion);
  EXPECT_FALSE(t.manifest.at("options").contains("threads")) << "threads never change the output";
  EXPECT_EQ(t.ego.size(), 120u);
}

// ---- statistics --------------------------------------------------------------------------

TEST(SynthShare, RoadsideOnlyShareAndObjectsPerFrameArePlausible) {
  const GeneratedData& g = medium();
  size_t labels = 0, inf_only = 0, frames_with = 0;
  for (const auto& p : g.dataset.coop) {
    size_t here = 0;
    for (const auto& l : p.labels) {
      ++labels;
      here += l.from_side == spd::FromSide::Inf;
    }
    inf_only += here;
    frames_with += here > 0;
  }
  const double share = static_cast<double>(inf_only) / static_cast<double>(labels);
  const double per_pair = static_cast<double>(labels) / static_cast<double>(g.dataset.coop.size());
  const double paired = static_cast<double>(g.dataset.coop.size()) / static_cast<double>(g.dataset.vehicle.size());
  std::printf("roadside-only share %.1f%%, %.1f cooperative objects per pair, %.1f%% of pairs with a "
              "roadside-only object, %.1f%% of vehicle frames paired\n",
              100 * share, per_pair, 100.0 * static_cast<double>(frames_with) / static_cast<double>(g.dataset.coop.size()),
              100 * paired);
  EXPECT_GT(share, 0.30);
  EXPECT_LT(share, 0.60);
  EXPECT_GT(per_pair, 12.0);
  EXPECT_LT(per_pair, 35.0);
  EXPECT_GT(static_cast<double>(frames_with), 0.9 * static_cast<double>(g.dataset.coop.size()));
  EXPECT_GT(paired, 0.8);
  EXPECT_LT(paired, 0.95);
}

// Roadside labels brought into the vehicle frame by the written calibration and the SPD offset
// land near their cooperative box: not exactly (noise, bias residual, time offset) but within
// the rules-v1 matching radius, and nearer to it than to any other box.
TEST(SynthShare, RoadsideLabelsMatchTheirBoxWithin3m) {
  const GeneratedData& g = medium();
  size_t n = 0, ok = 0;
  double worst = 0;
  for (const auto& p : g.dataset.coop) {
    const auto& v = *g.dataset.find_vehicle(p.vehicle_frame);
    const auto& i = *g.dataset.find_infra(p.infrastructure_frame);
    const geom::Rigid3 T = spd::infra_lidar_to_vehicle_lidar(i.calib, v.calib, p.system_error_offset);
    std::map<std::string, Eigen::Vector3d> inf;
    for (const auto& l : i.labels_virtuallidar) inf[l.token] = T * l.center;
    for (const auto& l : p.labels) {
      if (l.inf_token == "-1") continue;
      ++n;
      const Eigen::Vector3d q = inf.at(l.inf_token);
      const double d = (q - l.center).head<2>().norm();
      worst = std::max(worst, d);
      bool nearest = true;
      for (const auto& o : p.labels)
        if (&o != &l && (q - o.center).head<2>().norm() < d) nearest = false;
      ok += d <= 3.0 && nearest;
    }
  }
  std::printf("roadside labels within 3 m and nearest to their own box: %.2f%% of %zu (worst %.2f m)\n",
              100.0 * static_cast<double>(ok) / static_cast<double>(n), n, worst);
  EXPECT_GT(n, 3000u);
  EXPECT_GE(static_cast<double>(ok), 0.97 * static_cast<double>(n));
}

TEST(SynthShare, WithoutNoiseTheOffsetCorrectsExactly) {
  SynthOptions o = small_options(9);
  o.images = ImageMode::None;
  o.noise = NoiseMode::Off;
  const GeneratedData g = generate_dataset(o);
  std::map<std::pair<std::string, std::string>, const TruthObject*> truth;
  for (const auto& t : g.truth.objects)
    if (t.labelled) truth[{t.vehicle_frame, t.token}] = &t;
  size_t n = 0;
  for (const auto& p : g.dataset.coop) {
    const auto& v = *g.dataset.find_vehicle(p.vehicle_frame);
    const auto& i = *g.dataset.find_infra(p.infrastructure_frame);
    const geom::Rigid3 T = spd::infra_lidar_to_vehicle_lidar(i.calib, v.calib, p.system_error_offset);
    EXPECT_GT(std::hypot(p.system_error_offset.delta_x, p.system_error_offset.delta_y), 0.4);
    std::map<std::string, const spd::Label*> inf;
    for (const auto& l : i.labels_virtuallidar) inf[l.token] = &l;
    for (const auto& l : p.labels) {
      const TruthObject& t = *truth.at({p.vehicle_frame, l.token});
      EXPECT_LT((l.center - t.position).norm(), 1e-9) << "labels are exact";
      if (l.inf_token == "-1" || t.behaviour != "parked") continue;
      ++n;  // a parked object is where it was at the roadside's timestamp too
      EXPECT_LT((T * inf.at(l.inf_token)->center - l.center).norm(), 1e-6);
    }
  }
  EXPECT_GT(n, 10u);
}

// ---- the scripted ego: rules-v1 command and maneuver-QA rules on clean frames ---------------

struct RuleResult {
  std::string command;
  char qa;
};

// rules-v1 "Planning targets", applied to the true LiDAR poses of one sequence.
RuleResult apply_rules(const std::vector<const TruthEgo*>& seq, size_t k) {
  const TruthEgo& e0 = *seq[k];
  const auto position = [&](int64_t t) -> std::optional<Eigen::Vector2d> {
    for (size_t i = 0; i + 1 < seq.size(); ++i)
      if (seq[i]->timestamp <= t && t <= seq[i + 1]->timestamp) {
        const double f = static_cast<double>(t - seq[i]->timestamp) / static_cast<double>(seq[i + 1]->timestamp - seq[i]->timestamp);
        return Eigen::Vector2d(seq[i]->x + f * (seq[i + 1]->x - seq[i]->x), seq[i]->y + f * (seq[i + 1]->y - seq[i]->y));
      }
    return std::nullopt;
  };
  const auto local = [&](const Eigen::Vector2d& p) {  // [x_lateral (right +), y_forward]
    const Eigen::Vector2d d = p - Eigen::Vector2d(e0.x, e0.y);
    const double fwd = std::cos(e0.yaw) * d.x() + std::sin(e0.yaw) * d.y();
    const double left = -std::sin(e0.yaw) * d.x() + std::cos(e0.yaw) * d.y();
    return Eigen::Vector2d(-left, fwd);
  };
  std::array<Eigen::Vector2d, 6> w;
  for (int i = 0; i < 6; ++i) w[static_cast<size_t>(i)] = local(*position(e0.timestamp + 500000LL * (i + 1)));
  const auto prev = position(e0.timestamp - 500000);
  const double v_first = w[0].norm() / 0.5;
  const double v0 = prev ? local(*prev).norm() / 0.5 : v_first;
  const double v_last = (w[5] - w[4]).norm() / 0.5;
  const double psi = std::atan2(w[5].x() - w[4].x(), w[5].y() - w[4].y());
  const double x6 = w[5].x(), y6 = w[5].y();
  RuleResult r;
  if (w[5].norm() < 1.0) r.command = "STOP";
  else if (std::abs(psi) >= 0.35 && std::abs(x6) >= 1.0) r.command = x6 > 0 ? "TURN_RIGHT" : "TURN_LEFT";
  else if (std::abs(x6) >= 1.0) r.command = "LATERAL_SHIFT";
  else if (v0 > 1.0 && v_last < 0.7 * v0) r.command = "SLOW_DOWN";
  else r.command = "GO_STRAIGHT";
  const double dv = v_last - v_first;
  if (std::abs(x6) >= 1.5) r.qa = 'D';
  else if (y6 < 2.0 || dv <= -3.0) r.qa = 'C';
  else if (dv <= -1.0) r.qa = 'B';
  else if (dv >= 1.0) r.qa = 'E';
  else r.qa = 'A';
  return r;
}

void expect_scripts_hold(const Truth& truth, std::set<std::string>* commands, std::set<char>* letters) {
  std::map<std::string, std::vector<const TruthEgo*>> by_seq;
  for (const auto& e : truth.ego) by_seq[e.sequence_id].push_back(&e);
  for (const auto& [seq, rows] : by_seq)
    for (size_t k = 0; k < rows.size(); ++k) {
      if (!rows[k]->clean) continue;
      const RuleResult r = apply_rules(rows, k);
      EXPECT_EQ(r.command, rows[k]->maneuver) << seq << " frame " << rows[k]->vehicle_frame;
      EXPECT_EQ(r.qa, rows[k]->qa) << seq << " frame " << rows[k]->vehicle_frame;
      if (commands) commands->insert(rows[k]->maneuver);
      if (letters) letters->insert(rows[k]->qa);
    }
}

TEST(SynthCommands, CleanFramesGiveTheScriptedCommandAndAnswer) {
  std::set<std::string> commands;
  std::set<char> letters;
  expect_scripts_hold(medium().truth, &commands, &letters);
  EXPECT_EQ(commands, (std::set<std::string>{"GO_STRAIGHT", "TURN_LEFT", "TURN_RIGHT", "LATERAL_SHIFT", "STOP", "SLOW_DOWN"}));
  EXPECT_EQ(letters, (std::set<char>{'A', 'B', 'C', 'D', 'E'}));
  size_t clean = 0;
  for (const auto& e : medium().truth.ego) clean += e.clean;
  EXPECT_GT(clean, 150u);
}

// ---- the knobs later tests use -----------------------------------------------------------

SynthOptions knob_options(uint64_t seed) {
  SynthOptions o;
  o.seed = seed;
  o.sequences = 2;
  o.frames = 120;
  o.images = ImageMode::None;
  return o;
}

TEST(SynthKnobs, ForcedEgoScripts) {
  SynthOptions o = knob_options(31);
  o.ego_script = EgoScriptKind::Straight;
  o.ego_speed = 7.0;
  const GeneratedData straight = generate_dataset(o);
  for (const auto& e : straight.truth.ego) {
    EXPECT_NEAR(e.speed, 7.0, 1e-9);
    EXPECT_EQ(e.maneuver, "GO_STRAIGHT");
    EXPECT_EQ(e.qa, 'A');
  }
  expect_scripts_hold(straight.truth, nullptr, nullptr);
  for (const auto& [kind, name] : {std::pair{EgoScriptKind::RightTurn, "TURN_RIGHT"}, std::pair{EgoScriptKind::LeftTurn, "TURN_LEFT"}}) {
    o.ego_script = kind;
    o.frames = 180;
    const GeneratedData g = generate_dataset(o);
    size_t turning = 0;
    for (const auto& e : g.truth.ego) turning += e.clean && e.maneuver == name;
    EXPECT_GT(turning, 10u) << name;
    expect_scripts_hold(g.truth, nullptr, nullptr);
  }
}

TEST(SynthKnobs, FrameCountsAndActorRange) {
  SynthOptions o = knob_options(32);
  o.frames_per_sequence = {30, 0};
  o.actors_min = o.actors_max = 12;
  const GeneratedData g = generate_dataset(o);
  std::map<std::string, int> frames;
  for (const auto& v : g.dataset.vehicle) ++frames[v.sequence_id];
  EXPECT_EQ(frames.at("0000"), 30);
  EXPECT_EQ(frames.at("0003"), 120);
  for (const auto& s : g.truth.manifest.at("sequences")) EXPECT_EQ(s.at("actors").get<int>(), 12);
  o.actors_min = o.actors_max = 0;
  const GeneratedData empty = generate_dataset(o);
  for (const auto& p : empty.dataset.coop) EXPECT_TRUE(p.labels.empty());
}

TEST(SynthKnobs, NoRoadsideOnlyObjects) {
  SynthOptions o = knob_options(33);
  o.no_roadside_only = true;
  const GeneratedData g = generate_dataset(o);
  size_t labels = 0;
  for (const auto& p : g.dataset.coop)
    for (const auto& l : p.labels) {
      ++labels;
      EXPECT_NE(l.from_side, spd::FromSide::Inf) << p.vehicle_frame;
    }
  EXPECT_GT(labels, 100u);
}

TEST(SynthKnobs, SingleFrameActorIsObservedOnce) {
  SynthOptions o = knob_options(34);
  o.single_frame_actor = true;
  const GeneratedData g = generate_dataset(o);
  for (const auto& s : g.truth.manifest.at("sequences")) {
    ASSERT_TRUE(s.contains("single_frame_actor"));
    const std::string track = s.at("single_frame_actor").at("track_id");
    const std::string frame = s.at("single_frame_actor").at("vehicle_frame");
    int seen = 0;
    for (const auto& p : g.dataset.coop)
      for (const auto& l : p.labels)
        if (l.track_id == track) {
          ++seen;
          EXPECT_EQ(p.vehicle_frame, frame);
          EXPECT_NE(l.veh_track_id, "-1") << "the ego camera sees it";
        }
    EXPECT_EQ(seen, 1) << track;
    bool key = false;
    for (const auto& e : g.truth.ego) key |= e.vehicle_frame == frame && e.key_frame;
    EXPECT_TRUE(key) << "it appears at a key frame";
  }
}

// ---- atomic output -----------------------------------------------------------------------

TEST(SynthAtomic, ExistingOutputIsRefusedAndLeftUntouched) {
  const fs::path dir = testing::temp_dir("atomic") / "out";
  fs::create_directories(dir);
  { std::ofstream(dir / "keep.txt") << "mine"; }
  SynthOptions o = small_options();
  o.sequences = 1;
  o.frames = 20;
  o.images = ImageMode::None;
  EXPECT_THROW(generate_tree(o, dir), std::runtime_error);
  EXPECT_EQ(read_file(dir / "keep.txt"), "mine");
  EXPECT_FALSE(fs::exists(dir / "V2X-Seq-SPD"));
  EXPECT_FALSE(fs::exists(staging_path(dir)));

  // The command line refuses too, with a non-zero exit code.
  const std::string cmd = std::string(COVLM_BINARY) + " synth --out " + dir.string() +
                          " --seed 1 --sequences 1 --frames 20 --images none > /dev/null 2>&1";
  const int rc = std::system(cmd.c_str());
  EXPECT_NE(WEXITSTATUS(rc), 0);
  EXPECT_EQ(read_file(dir / "keep.txt"), "mine");

  // --force replaces it, once the new tree is complete.
  o.force = true;
  const TreeSummary s = generate_tree(o, dir);
  EXPECT_EQ(s.vehicle_frames, 20u);
  EXPECT_FALSE(fs::exists(dir / "keep.txt"));
  EXPECT_TRUE(fs::exists(dir / "V2X-Seq-SPD/cooperative/data_info.json"));
  EXPECT_TRUE(fs::exists(dir / "ground-truth/ego.jsonl"));
  for (const auto& e : fs::directory_iterator(dir.parent_path()))
    EXPECT_EQ(e.path().filename().string().find(".partial-"), std::string::npos) << e.path();
}

TEST(SynthAtomic, FailedRunLeavesNothingBehind) {
  const fs::path dir = testing::temp_dir("atomic-fail") / "out";
  SynthOptions o = small_options();
  o.split_file = testing::temp_dir("atomic-fail-split") / "missing.json";
  EXPECT_THROW(generate_tree(o, dir), std::runtime_error);
  EXPECT_FALSE(fs::exists(dir));
  EXPECT_FALSE(fs::exists(staging_path(dir)));
}

// ---- the reader ----------------------------------------------------------------------------

TEST(SynthReader, GeneratedTreeReadsWithoutProblems) {
  const fs::path spd = small_tree() / "V2X-Seq-SPD";
  const spd::Dataset ds = spd::read_dataset(spd);
  for (const auto& p : ds.problems) ADD_FAILURE() << spd::to_string(p);
  EXPECT_EQ(ds.vehicle.size(), 120u);
  EXPECT_EQ(ds.coop.size(), read_json(spd / "cooperative/data_info.json").size());
  EXPECT_EQ(ds.maps.size(), 2u);
}

}  // namespace
}  // namespace covlm::synth
