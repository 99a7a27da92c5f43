// The SPD reader (builder/spd/reader.h) and `covlm inspect`: small trees written with the
// writer, then read back whole, in every accepted variant, and with one defect at a time.
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>
#include <sstream>
#include <type_traits>
#include <string>
#include <vector>

#include "builder/spd/reader.h"
#include "builder/spd/summary.h"
#include "builder/spd/transforms.h"
#include "builder/spd/writer.h"
#include "tests/fixtures.h"

namespace covlm::spd {
namespace {
namespace fs = std::filesystem;
using ojson = nlohmann::ordered_json;

// ---------------------------------------------------------------------------------------------
// Building small trees

std::string six(int i) {
  char buf[16];
  std::snprintf(buf, sizeof buf, "%06d", i);
  return buf;
}

Eigen::Matrix3d rot_xyz(double roll, double pitch, double yaw) {
  return (Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()) *
          Eigen::AngleAxisd(pitch, Eigen::Vector3d::UnitY()) *
          Eigen::AngleAxisd(roll, Eigen::Vector3d::UnitX()))
      .toRotationMatrix();
}

// LiDAR (x forward, y left, z up) to an OpenCV camera (x right, y down, z forward), slightly
// pitched, so the matrix has no zero entries to hide mistakes in.
Eigen::Matrix3d lidar_to_camera_rotation() {
  Eigen::Matrix3d axes;
  axes << 0, -1, 0, 0, 0, -1, 1, 0, 0;
  return axes * rot_xyz(0.01, 0.05, -0.02);
}

Label make_label(int seed, ObjectClass type) {
  Label l;
  l.token = "46870de4-7673-3fee-acbc-" + std::to_string(100000000000 + seed);
  l.type = type;
  l.track_id = six(2900 + seed);
  l.truncated_state = seed % 3;
  l.occluded_state = (seed + 1) % 3;
  l.alpha = -0.034323 + 0.01 * seed;  // stays within [-2 pi, 2 pi] for every seed used
  l.box2d = {865.51 + seed, 567.81, 928.40 + seed, 615.92};
  l.h = 1.570357;
  l.w = 1.8234;
  l.l = 4.251301 + 0.01 * seed;
  l.center = Eigen::Vector3d(27.5 + seed, 4.712578 - seed, -0.922006);
  l.yaw = 0.25 + 0.01 * seed;
  return l;
}

CoopLabel make_coop_label(int seed, ObjectClass type, FromSide side, const std::string& veh_frame,
                          const std::string& inf_frame) {
  CoopLabel c;
  static_cast<Label&>(c) = make_label(seed, type);
  c.from_side = side;
  c.veh_pointcloud_timestamp = 1626155123881356;
  c.inf_pointcloud_timestamp = 1626155123944230;
  c.veh_frame_id = veh_frame;
  c.inf_frame_id = inf_frame;
  if (side != FromSide::Inf) {
    c.veh_track_id = six(9500 + seed);
    c.veh_token = c.token;
  }
  if (side != FromSide::Veh) {
    c.inf_track_id = six(7700 + seed);
    c.inf_token = "inf-" + c.token;
  }
  return c;
}

// One sequence "0000": `nv` vehicle frames 000000.., `ni` infrastructure frames from 000010
// (a separate number space), and a pair per vehicle frame up to min(nv, ni).
Dataset make_dataset(int nv = 3, int ni = 3) {
  Dataset ds;
  const int64_t t0 = 1626155122981522;
  for (int i = 0; i < nv; ++i) {
    VehicleFrame f;
    f.frame_id = six(i);
    f.sequence_id = "0000";
    const std::string id = f.frame_id;
    f.image_path = "image/" + id + ".jpg";
    f.pointcloud_path = "velodyne/" + id + ".pcd";
    f.calib_camera_intrinsic_path = "calib/camera_intrinsic/" + id + ".json";
    f.calib_lidar_to_camera_path = "calib/lidar_to_camera/" + id + ".json";
    f.calib_lidar_to_novatel_path = "calib/lidar_to_novatel/" + id + ".json";
    f.calib_novatel_to_world_path = "calib/novatel_to_world/" + id + ".json";
    f.label_camera_std_path = "label/camera/" + id + ".json";
    f.label_lidar_std_path = "label/lidar/" + id + ".json";
    f.intersection_loc = "yizhuang06";
    f.pointcloud_timestamp = t0 + 100000 * i;
    f.image_timestamp = f.pointcloud_timestamp + 79478;
    f.start_frame_id = six(0);
    f.end_frame_id = six(nv - 1);
    f.num_frames = nv;
    f.calib.intrinsics.K << 1000.5, 0, 960.25, 0, 1001.75, 540.125, 0, 0, 1;
    f.calib.intrinsics.D = {-0.31, 0.12, 0.001, -0.002, 0.0};
    f.calib.lidar_to_camera = {lidar_to_camera_rotation(), {0.12, -0.35, -0.61}};
    f.calib.lidar_to_novatel = {rot_xyz(0.002, -0.004, 0.02), {0.5, 0.01, 1.8}};
    f.calib.novatel_to_world = {rot_xyz(0.001, 0.003, 0.3 + 0.01 * i),
                                {2636.19 + 1.1 * i, 1745.02 + 0.2 * i, 21.44}};
    f.labels_lidar = {make_label(10 * i, ObjectClass::Car),
                      make_label(10 * i + 1, ObjectClass::Pedestrian),
                      make_label(10 * i + 2, ObjectClass::TrafficCone)};
    f.labels_camera = {make_label(10 * i + 5, ObjectClass::Car),
                       make_label(10 * i + 6, ObjectClass::Bus)};
    ds.vehicle.push_back(std::move(f));
  }
  for (int i = 0; i < ni; ++i) {
    InfraFrame f;
    f.frame_id = six(10 + i);
    f.sequence_id = "0000";
    const std::string id = f.frame_id;
    f.image_path = "image/" + id + ".jpg";
    f.pointcloud_path = "velodyne/" + id + ".pcd";
    f.calib_camera_intrinsic_path = "calib/camera_intrinsic/" + id + ".json";
    f.calib_virtuallidar_to_camera_path = "calib/virtuallidar_to_camera/" + id + ".json";
    f.calib_virtuallidar_to_world_path = "calib/virtuallidar_to_world/" + id + ".json";
    f.label_camera_std_path = "label/camera/" + id + ".json";
    f.label_lidar_std_path = "label/virtuallidar/" + id + ".json";
    f.intersection_loc = "yizhuang06";
    f.camera_ip = "172_18_9_101";
    f.camera_id = "1";
    f.lidar_id = "151";
    f.pointcloud_timestamp = t0 + 62900 + 100000 * i;
    f.image_timestamp = f.pointcloud_timestamp + 40000;
    f.valid_frames_splits = {{six(10), six(10 + ni - 1)}};
    f.num_frames = ni;
    f.calib.intrinsics.K << 2100.5, 0, 955.5, 0, 2098.25, 530.75, 0, 0, 1;
    f.calib.intrinsics.D = {-0.2, 0.05, 0, 0, 0};
    f.calib.virtuallidar_to_camera = {lidar_to_camera_rotation() * rot_xyz(0, 0.2, 0),
                                      {0.3, 5.1, 0.2}};
    f.calib.virtuallidar_to_world = {rot_xyz(0.01, -0.02, 1.9), {2675.5, 1720.25, 26.5}};
    f.labels_virtuallidar = {make_label(100 + 10 * i, ObjectClass::Truck),
                             make_label(101 + 10 * i, ObjectClass::Cyclist)};
    f.labels_camera = {make_label(105 + 10 * i, ObjectClass::Truck)};
    ds.infra.push_back(std::move(f));
  }
  for (int i = 0; i < std::min(nv, ni); ++i) {
    CoopPair p;
    p.vehicle_frame = six(i);
    p.infrastructure_frame = six(10 + i);
    p.vehicle_sequence = p.infrastructure_sequence = "0000";
    p.system_error_offset = {-0.7 + 0.1 * i, -0.13999999999999996};
    p.labels = {make_coop_label(200 + i, ObjectClass::Car, FromSide::Veh, p.vehicle_frame,
                                p.infrastructure_frame),
                make_coop_label(210 + i, ObjectClass::Truck, FromSide::Inf, p.vehicle_frame,
                                p.infrastructure_frame),
                make_coop_label(220 + i, ObjectClass::Van, FromSide::Coop, p.vehicle_frame,
                                p.infrastructure_frame)};
    ds.coop.push_back(std::move(p));
  }
  // Each cooperative box agrees with its pair: the frames' point-cloud times, and side tokens
  // of boxes those frames have (a different box per cooperative box).
  for (auto& p : ds.coop) {
    const VehicleFrame& vf = ds.vehicle[static_cast<size_t>(std::stoi(p.vehicle_frame))];
    const InfraFrame& inf = ds.infra[static_cast<size_t>(std::stoi(p.infrastructure_frame) - 10)];
    std::vector<std::string> veh_tokens, inf_tokens;
    for (const auto* side : {&vf.labels_lidar, &vf.labels_camera})
      for (const auto& l : *side) veh_tokens.push_back(l.token);
    for (const auto* side : {&inf.labels_virtuallidar, &inf.labels_camera})
      for (const auto& l : *side) inf_tokens.push_back(l.token);
    size_t nv_used = 0, ni_used = 0;
    for (auto& l : p.labels) {
      l.veh_pointcloud_timestamp = vf.pointcloud_timestamp;
      l.inf_pointcloud_timestamp = inf.pointcloud_timestamp;
      if (l.veh_token != "-1") l.veh_token = veh_tokens.at(nv_used++);
      if (l.inf_token != "-1") l.inf_token = inf_tokens.at(ni_used++);
    }
  }
  return ds;
}

std::string read_text(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// Replaces the first `from` in the file; fails the test if it is not there.
void edit_text(const fs::path& p, const std::string& from, const std::string& to) {
  std::string s = read_text(p);
  const size_t at = s.find(from);
  ASSERT_NE(at, std::string::npos) << from << " not in " << p;
  s.replace(at, from.size(), to);
  write_text_file(p, s);
}

void edit_json(const fs::path& p, const std::function<void(ojson&)>& edit) {
  ojson j = ojson::parse(read_text(p));
  edit(j);
  write_text_file(p, j.dump());
}

// ---------------------------------------------------------------------------------------------
// Comparing records (types.h has no operator==; these name the field that differs)

void expect_label_eq(const Label& a, const Label& b) {
  EXPECT_EQ(a.token, b.token);
  EXPECT_EQ(a.type, b.type);
  EXPECT_EQ(a.track_id, b.track_id);
  EXPECT_EQ(a.truncated_state, b.truncated_state);
  EXPECT_EQ(a.occluded_state, b.occluded_state);
  EXPECT_EQ(a.alpha, b.alpha);
  EXPECT_EQ(a.box2d.xmin, b.box2d.xmin);
  EXPECT_EQ(a.box2d.ymin, b.box2d.ymin);
  EXPECT_EQ(a.box2d.xmax, b.box2d.xmax);
  EXPECT_EQ(a.box2d.ymax, b.box2d.ymax);
  EXPECT_EQ(a.h, b.h);
  EXPECT_EQ(a.w, b.w);
  EXPECT_EQ(a.l, b.l);
  EXPECT_EQ(a.center, b.center);
  EXPECT_EQ(a.yaw, b.yaw);
}

void expect_coop_label_eq(const CoopLabel& a, const CoopLabel& b) {
  expect_label_eq(a, b);
  EXPECT_EQ(a.from_side, b.from_side);
  EXPECT_EQ(a.veh_pointcloud_timestamp, b.veh_pointcloud_timestamp);
  EXPECT_EQ(a.inf_pointcloud_timestamp, b.inf_pointcloud_timestamp);
  EXPECT_EQ(a.veh_frame_id, b.veh_frame_id);
  EXPECT_EQ(a.inf_frame_id, b.inf_frame_id);
  EXPECT_EQ(a.veh_track_id, b.veh_track_id);
  EXPECT_EQ(a.inf_track_id, b.inf_track_id);
  EXPECT_EQ(a.veh_token, b.veh_token);
  EXPECT_EQ(a.inf_token, b.inf_token);
}

template <class L>
void expect_labels_eq(const std::vector<L>& a, const std::vector<L>& b) {
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) {
    SCOPED_TRACE("label " + std::to_string(i));
    if constexpr (std::is_same_v<L, CoopLabel>)
      expect_coop_label_eq(a[i], b[i]);
    else
      expect_label_eq(a[i], b[i]);
  }
}

// Rotations are projected onto SO(3) on reading, which may move the last bits; `tol` 0 means
// bit-exact (reading the same values twice).
void expect_rigid_eq(const geom::Rigid3& a, const geom::Rigid3& b, double tol) {
  EXPECT_LE((a.R - b.R).cwiseAbs().maxCoeff(), tol) << a.R << "\nvs\n" << b.R;
  EXPECT_EQ(a.t, b.t);
}

// The roadside projection is read as the general 3x3 it is, never projected.
void expect_rigid_eq(const geom::Affine3& a, const geom::Affine3& b, double tol) {
  EXPECT_LE((a.A - b.A).cwiseAbs().maxCoeff(), tol) << a.A << "\nvs\n" << b.A;
  EXPECT_EQ(a.t, b.t);
}

void expect_intrinsics_eq(const Intrinsics& a, const Intrinsics& b) {
  EXPECT_EQ(a.K, b.K);
  EXPECT_EQ(a.D, b.D);
  EXPECT_EQ(a.from_P, b.from_P);
}

void expect_vehicle_eq(const VehicleFrame& a, const VehicleFrame& b, double tol) {
  SCOPED_TRACE("vehicle frame " + b.frame_id);
  EXPECT_EQ(a.frame_id, b.frame_id);
  EXPECT_EQ(a.sequence_id, b.sequence_id);
  EXPECT_EQ(a.image_path, b.image_path);
  EXPECT_EQ(a.pointcloud_path, b.pointcloud_path);
  EXPECT_EQ(a.calib_camera_intrinsic_path, b.calib_camera_intrinsic_path);
  EXPECT_EQ(a.calib_lidar_to_camera_path, b.calib_lidar_to_camera_path);
  EXPECT_EQ(a.calib_lidar_to_novatel_path, b.calib_lidar_to_novatel_path);
  EXPECT_EQ(a.calib_novatel_to_world_path, b.calib_novatel_to_world_path);
  EXPECT_EQ(a.label_camera_std_path, b.label_camera_std_path);
  EXPECT_EQ(a.label_lidar_std_path, b.label_lidar_std_path);
  EXPECT_EQ(a.intersection_loc, b.intersection_loc);
  EXPECT_EQ(a.image_timestamp, b.image_timestamp);
  EXPECT_EQ(a.pointcloud_timestamp, b.pointcloud_timestamp);
  EXPECT_EQ(a.start_frame_id, b.start_frame_id);
  EXPECT_EQ(a.end_frame_id, b.end_frame_id);
  EXPECT_EQ(a.num_frames, b.num_frames);
  expect_intrinsics_eq(a.calib.intrinsics, b.calib.intrinsics);
  expect_rigid_eq(a.calib.lidar_to_camera, b.calib.lidar_to_camera, tol);
  expect_rigid_eq(a.calib.lidar_to_novatel, b.calib.lidar_to_novatel, tol);
  expect_rigid_eq(a.calib.novatel_to_world, b.calib.novatel_to_world, tol);
  expect_labels_eq(a.labels_lidar, b.labels_lidar);
  expect_labels_eq(a.labels_camera, b.labels_camera);
  EXPECT_EQ(a.image_present, b.image_present);
  EXPECT_EQ(a.pointcloud_present, b.pointcloud_present);
}

void expect_infra_eq(const InfraFrame& a, const InfraFrame& b, double tol) {
  SCOPED_TRACE("infrastructure frame " + b.frame_id);
  EXPECT_EQ(a.frame_id, b.frame_id);
  EXPECT_EQ(a.sequence_id, b.sequence_id);
  EXPECT_EQ(a.image_path, b.image_path);
  EXPECT_EQ(a.pointcloud_path, b.pointcloud_path);
  EXPECT_EQ(a.calib_camera_intrinsic_path, b.calib_camera_intrinsic_path);
  EXPECT_EQ(a.calib_virtuallidar_to_camera_path, b.calib_virtuallidar_to_camera_path);
  EXPECT_EQ(a.calib_virtuallidar_to_world_path, b.calib_virtuallidar_to_world_path);
  EXPECT_EQ(a.label_camera_std_path, b.label_camera_std_path);
  EXPECT_EQ(a.label_lidar_std_path, b.label_lidar_std_path);
  EXPECT_EQ(a.intersection_loc, b.intersection_loc);
  EXPECT_EQ(a.camera_ip, b.camera_ip);
  EXPECT_EQ(a.camera_id, b.camera_id);
  EXPECT_EQ(a.lidar_id, b.lidar_id);
  EXPECT_EQ(a.image_timestamp, b.image_timestamp);
  EXPECT_EQ(a.pointcloud_timestamp, b.pointcloud_timestamp);
  ASSERT_EQ(a.valid_frames_splits.size(), b.valid_frames_splits.size());
  for (size_t i = 0; i < a.valid_frames_splits.size(); ++i) {
    EXPECT_EQ(a.valid_frames_splits[i].start_frame_id, b.valid_frames_splits[i].start_frame_id);
    EXPECT_EQ(a.valid_frames_splits[i].end_frame_id, b.valid_frames_splits[i].end_frame_id);
  }
  EXPECT_EQ(a.num_frames, b.num_frames);
  expect_intrinsics_eq(a.calib.intrinsics, b.calib.intrinsics);
  expect_rigid_eq(a.calib.virtuallidar_to_camera, b.calib.virtuallidar_to_camera, tol);
  expect_rigid_eq(a.calib.virtuallidar_to_world, b.calib.virtuallidar_to_world, tol);
  expect_labels_eq(a.labels_virtuallidar, b.labels_virtuallidar);
  expect_labels_eq(a.labels_camera, b.labels_camera);
  EXPECT_EQ(a.image_present, b.image_present);
  EXPECT_EQ(a.pointcloud_present, b.pointcloud_present);
}

void expect_coop_eq(const CoopPair& a, const CoopPair& b) {
  SCOPED_TRACE("pair " + b.vehicle_frame);
  EXPECT_EQ(a.vehicle_frame, b.vehicle_frame);
  EXPECT_EQ(a.infrastructure_frame, b.infrastructure_frame);
  EXPECT_EQ(a.vehicle_sequence, b.vehicle_sequence);
  EXPECT_EQ(a.infrastructure_sequence, b.infrastructure_sequence);
  EXPECT_EQ(a.system_error_offset.delta_x, b.system_error_offset.delta_x);
  EXPECT_EQ(a.system_error_offset.delta_y, b.system_error_offset.delta_y);
  expect_labels_eq(a.labels, b.labels);
}

// `tol` as for expect_rigid_eq.
void expect_dataset_eq(const Dataset& a, const Dataset& b, double tol) {
  ASSERT_EQ(a.vehicle.size(), b.vehicle.size());
  ASSERT_EQ(a.infra.size(), b.infra.size());
  ASSERT_EQ(a.coop.size(), b.coop.size());
  for (size_t i = 0; i < a.vehicle.size(); ++i) expect_vehicle_eq(a.vehicle[i], b.vehicle[i], tol);
  for (size_t i = 0; i < a.infra.size(); ++i) expect_infra_eq(a.infra[i], b.infra[i], tol);
  for (size_t i = 0; i < a.coop.size(); ++i) expect_coop_eq(a.coop[i], b.coop[i]);
}

std::string describe(const std::vector<Problem>& ps) {
  std::string out;
  for (const auto& p : ps) out += "  " + to_string(p) + "\n";
  return out.empty() ? "  (no problems)\n" : out;
}

// ---------------------------------------------------------------------------------------------
// Fixture: a fresh temp dir per test, the canonical dataset written into it.

class SpdReader : public ::testing::Test {
 protected:
  void SetUp() override {
    static std::atomic<int> counter{0};
    dir_ = fs::temp_directory_path() /
           ("covlm_spd_reader_" + std::to_string(::getpid()) + "_" + std::to_string(counter++));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    written_ = make_dataset();
  }
  void TearDown() override {
    std::error_code ec;
    fs::remove_all(dir_, ec);
  }

  // Writes `ds` (default: written_) under dir_/name and returns that root.
  fs::path write(const std::string& name = "tree", const WriteVariants& v = {}) {
    return write(written_, name, v);
  }
  fs::path write(const Dataset& ds, const std::string& name, const WriteVariants& v = {}) {
    const fs::path root = dir_ / name;
    write_dataset_json(ds, root, v);
    return root;
  }
  static Dataset read(const fs::path& root, int threads = 2) {
    ReadOptions o;
    o.threads = threads;
    return read_dataset(root, o);
  }

  // The one problem naming `file` and `field`; fails the test (and shows every problem) if there
  // is none. `expect_only`: no other problem either.
  static Problem problem_at(const Dataset& ds, const std::string& file, const std::string& field,
                            bool expect_only = true) {
    Problem found;
    size_t hits = 0;
    for (const auto& p : ds.problems)
      if (p.file == file && p.field == field) {
        found = p;
        ++hits;
      }
    EXPECT_EQ(hits, 1u) << "looking for " << file << " field '" << field << "' in\n"
                        << describe(ds.problems);
    if (expect_only) {
      EXPECT_EQ(ds.problems.size(), 1u) << describe(ds.problems);
    }
    return found;
  }

  fs::path dir_;
  Dataset written_;
};

// ---------------------------------------------------------------------------------------------
// Good trees

TEST_F(SpdReader, RoundTripEqualsWrittenRecords) {
  const Dataset ds = read(write());
  EXPECT_TRUE(ds.problems.empty()) << describe(ds.problems);
  expect_dataset_eq(ds, written_, 1e-12);
  EXPECT_EQ(ds.root, (dir_ / "tree").string());

  ASSERT_EQ(ds.vehicle_index.size(), 3u);
  ASSERT_EQ(ds.infra_index.size(), 3u);
  ASSERT_EQ(ds.coop_index.size(), 3u);
  ASSERT_NE(ds.find_vehicle("000002"), nullptr);
  EXPECT_EQ(ds.find_vehicle("000002")->pointcloud_timestamp,
            written_.vehicle[2].pointcloud_timestamp);
  ASSERT_NE(ds.find_infra("000011"), nullptr);
  EXPECT_EQ(ds.find_infra("000011")->frame_id, "000011");
  ASSERT_NE(ds.find_coop("000001"), nullptr);
  EXPECT_EQ(ds.find_coop("000001")->infrastructure_frame, "000011");
  EXPECT_EQ(ds.find_vehicle("000009"), nullptr);

  // Every loaded rotation is a proper rotation to machine precision.
  for (const auto& f : ds.vehicle) {
    EXPECT_LT(geom::orthonormality_error(f.calib.novatel_to_world.R), 1e-14);
    EXPECT_NEAR(f.calib.novatel_to_world.R.determinant(), 1.0, 1e-14);
  }
}

TEST_F(SpdReader, EveryWriteVariantLoadsLikeTheCanonicalForm) {
  const Dataset canonical = read(write("canonical"));
  ASSERT_TRUE(canonical.problems.empty()) << describe(canonical.problems);
  struct Case {
    const char* name;
    WriteVariants v;
  };
  std::vector<Case> cases = {{"flat_translation", {}}, {"unwrapped_lidar_to_novatel", {}},
                             {"intrinsics_as_P", {}},  {"num_frames_as_string", {}},
                             {"extra_keys", {}},       {"all", {}}};
  cases[0].v.flat_translation = true;
  cases[1].v.unwrapped_lidar_to_novatel = true;
  cases[2].v.intrinsics_as_P = true;
  cases[3].v.num_frames_as_string = true;
  cases[4].v.extra_keys = true;
  cases[5].v = {true, true, true, true, true};
  for (const auto& c : cases) {
    SCOPED_TRACE(c.name);
    const Dataset ds = read(write(c.name, c.v));
    EXPECT_TRUE(ds.problems.empty()) << describe(ds.problems);
    Dataset expected = canonical;
    if (c.v.intrinsics_as_P) {
      for (auto& f : expected.vehicle) f.calib.intrinsics.from_P = true;
      for (auto& f : expected.infra) f.calib.intrinsics.from_P = true;
    }
    expect_dataset_eq(ds, expected, 0.0);  // the same numbers, so bit-exact
  }
}

TEST_F(SpdReader, AcceptsEmptyOffsetIntegerTimestampsAndNestedIntrinsics) {
  const fs::path root = write();
  edit_json(root / "cooperative/data_info.json",
            [](ojson& j) { j[1]["system_error_offset"] = ""; });
  edit_json(root / "vehicle-side/data_info.json",
            [](ojson& j) { j[0]["pointcloud_timestamp"] = 1626155122981522; });
  edit_json(root / "vehicle-side/calib/camera_intrinsic/000001.json", [](ojson& j) {
    j["cam_K"] = {{1000.5, 0, 960.25}, {0, 1001.75, 540.125}, {0, 0, 1}};
    j.erase("cam_D");  // optional
  });
  const Dataset ds = read(root);
  EXPECT_TRUE(ds.problems.empty()) << describe(ds.problems);
  EXPECT_EQ(ds.coop[1].system_error_offset.delta_x, 0.0);
  EXPECT_EQ(ds.coop[1].system_error_offset.delta_y, 0.0);
  EXPECT_EQ(ds.vehicle[0].pointcloud_timestamp, 1626155122981522);
  EXPECT_EQ(ds.vehicle[1].calib.intrinsics.K, written_.vehicle[1].calib.intrinsics.K);
  EXPECT_TRUE(ds.vehicle[1].calib.intrinsics.D.empty());
}

TEST_F(SpdReader, SmallRotationDriftIsProjectedAndToleranceIsAnOption) {
  const fs::path root = write();
  const fs::path file = root / "infrastructure-side/calib/virtuallidar_to_world/000010.json";
  edit_json(file, [](ojson& j) { j["rotation"][0][1] = j["rotation"][0][1].get<double>() + 2e-4; });
  Dataset ds = read(root);
  EXPECT_TRUE(ds.problems.empty()) << describe(ds.problems);
  const Eigen::Matrix3d& R = ds.infra[0].calib.virtuallidar_to_world.R;
  EXPECT_LT(geom::orthonormality_error(R), 1e-14);
  EXPECT_LT((R - written_.infra[0].calib.virtuallidar_to_world.R).cwiseAbs().maxCoeff(), 2e-4);

  ReadOptions strict;
  strict.rotation_tolerance = 1e-5;
  ds = read_dataset(root, strict);
  const Problem p =
      problem_at(ds, "infrastructure-side/calib/virtuallidar_to_world/000010.json", "rotation");
  EXPECT_NE(p.message.find("not orthonormal"), std::string::npos) << p.message;
}

TEST_F(SpdReader, ListsMapsSortedAndCountsMediaPresent) {
  const fs::path root = write();
  write_text_file(root / "maps/yizhuang10.json", "{}");
  write_text_file(root / "maps/yizhuang06.json", "{}");
  write_text_file(root / "maps/notes.txt", "not a map");
  write_text_file(root / "vehicle-side/image/000001.jpg", "jpeg");
  write_text_file(root / "vehicle-side/velodyne/000000.pcd", "pcd");
  write_text_file(root / "vehicle-side/velodyne/000002.pcd", "pcd");
  write_text_file(root / "infrastructure-side/image/000012.jpg", "jpeg");
  const Dataset ds = read(root);
  EXPECT_TRUE(ds.problems.empty()) << describe(ds.problems);
  EXPECT_EQ(ds.maps, (std::vector<std::string>{"yizhuang06", "yizhuang10"}));
  EXPECT_FALSE(ds.vehicle[0].image_present);
  EXPECT_TRUE(ds.vehicle[1].image_present);
  EXPECT_TRUE(ds.vehicle[0].pointcloud_present);
  EXPECT_TRUE(ds.infra[2].image_present);

  const Summary s = summarize(ds);
  EXPECT_EQ(s.vehicle_images, 1u);
  EXPECT_EQ(s.vehicle_pointclouds, 2u);
  EXPECT_EQ(s.infra_images, 1u);
  EXPECT_EQ(s.infra_pointclouds, 0u);
}

TEST_F(SpdReader, LoadLabelsFalseReadsCalibrationOnly) {
  ReadOptions o;
  o.load_labels = false;
  const Dataset ds = read_dataset(write(), o);
  EXPECT_TRUE(ds.problems.empty()) << describe(ds.problems);
  EXPECT_TRUE(ds.vehicle[0].labels_lidar.empty());
  EXPECT_TRUE(ds.coop[0].labels.empty());
  expect_rigid_eq(ds.vehicle[0].calib.novatel_to_world, written_.vehicle[0].calib.novatel_to_world,
                  1e-12);
}

TEST_F(SpdReader, SummaryCountsSequencesClassesAndFromSide) {
  const Summary s = summarize(read(write()));
  EXPECT_EQ(s.vehicle_frames, 3u);
  EXPECT_EQ(s.infra_frames, 3u);
  EXPECT_EQ(s.coop_pairs, 3u);
  ASSERT_EQ(s.sequences.size(), 1u);
  EXPECT_EQ(s.sequences[0].sequence_id, "0000");
  EXPECT_EQ(s.sequences[0].coop_pairs, 3u);
  EXPECT_NEAR(s.sequences[0].vehicle_span_s, 0.2, 1e-9);
  EXPECT_EQ(s.sequences[0].intersections, (std::vector<std::string>{"yizhuang06"}));
  EXPECT_EQ(s.vehicle_lidar.by_class[static_cast<size_t>(ObjectClass::Car)], 3u);
  EXPECT_EQ(s.vehicle_lidar.total(), 9u);
  EXPECT_EQ(s.vehicle_camera.by_class[static_cast<size_t>(ObjectClass::Bus)], 3u);
  EXPECT_EQ(s.infra_virtuallidar.by_class[static_cast<size_t>(ObjectClass::Cyclist)], 3u);
  EXPECT_EQ(s.infra_camera.total(), 3u);
  EXPECT_EQ(s.coop.total(), 9u);
  EXPECT_EQ(s.coop_by_side[static_cast<size_t>(FromSide::Inf)]
                .by_class[static_cast<size_t>(ObjectClass::Truck)],
            3u);
  EXPECT_EQ(s.coop_by_side[static_cast<size_t>(FromSide::Coop)].total(), 3u);
  const std::string text = render_text(s);
  EXPECT_NE(text.find("0000"), std::string::npos) << text;
  EXPECT_NE(text.find("TrafficCone"), std::string::npos) << text;
  const ojson j = to_json(s);
  EXPECT_EQ(j["frames"]["cooperative_pairs"], 3);
  EXPECT_EQ(j["objects"]["cooperative_by_from_side"]["coop"]["Van"], 3);
}

// ---------------------------------------------------------------------------------------------
// One defect at a time: the right file and field, never a crash, the frame still there.

TEST_F(SpdReader, TruncatedJsonIsMalformedAndTheFrameStays) {
  const fs::path root = write();
  const fs::path file = root / "vehicle-side/label/lidar/000001.json";
  const std::string text = read_text(file);
  write_text_file(file, text.substr(0, text.size() / 2));
  const Dataset ds = read(root);
  ASSERT_EQ(ds.problems.size(), 1u) << describe(ds.problems);
  EXPECT_EQ(ds.problems[0].file, "vehicle-side/label/lidar/000001.json");
  EXPECT_NE(ds.problems[0].message.find("malformed JSON"), std::string::npos)
      << ds.problems[0].message;
  EXPECT_FALSE(
      ds.problems[0].field.empty());  // located by the SAX re-parse, e.g. "[1].3d_dimensions"
  EXPECT_EQ(ds.problems[0].field.front(), '[');
  ASSERT_EQ(ds.vehicle.size(), 3u);
  EXPECT_TRUE(ds.vehicle[1].labels_lidar.empty());
  expect_labels_eq(ds.vehicle[1].labels_camera, written_.vehicle[1].labels_camera);
  expect_rigid_eq(ds.vehicle[1].calib.novatel_to_world, written_.vehicle[1].calib.novatel_to_world,
                  1e-12);
}

TEST_F(SpdReader, NumberReplacedByStringNamesTheFieldAndDropsTheBox) {
  const fs::path root = write();
  edit_json(root / "vehicle-side/label/lidar/000000.json",
            [](ojson& j) { j[1]["3d_location"]["x"] = "27.5"; });
  const Dataset ds = read(root);
  const Problem p = problem_at(ds, "vehicle-side/label/lidar/000000.json", "[1].3d_location.x");
  EXPECT_NE(p.message.find("expected a number, found a string \"27.5\""), std::string::npos)
      << p.message;
  ASSERT_EQ(ds.vehicle[0].labels_lidar.size(), 2u);  // the broken box is left out, the others stay
  expect_label_eq(ds.vehicle[0].labels_lidar[1], written_.vehicle[0].labels_lidar[2]);
}

TEST_F(SpdReader, ScaledRotationReportsTheMeasuredError) {
  const fs::path root = write();
  edit_json(root / "vehicle-side/calib/lidar_to_camera/000002.json", [](ojson& j) {
    for (auto& row : j["rotation"])
      for (auto& v : row) v = v.get<double>() * 1.1;
  });
  const Dataset ds = read(root);
  const Problem p = problem_at(ds, "vehicle-side/calib/lidar_to_camera/000002.json", "rotation");
  // R^T R = 1.21 I, so the error is 0.21.
  EXPECT_NE(p.message.find("not orthonormal"), std::string::npos) << p.message;
  EXPECT_NE(p.message.find("0.21"), std::string::npos) << p.message;
  // Still stored as the nearest rotation, which here is the original.
  expect_rigid_eq(ds.vehicle[2].calib.lidar_to_camera, written_.vehicle[2].calib.lidar_to_camera,
                  1e-12);
}

TEST_F(SpdReader, ReflectionIsReported) {
  const fs::path root = write();
  edit_json(root / "vehicle-side/calib/lidar_to_novatel/000000.json", [](ojson& j) {
    for (auto& v : j["transform"]["rotation"][2]) v = -v.get<double>();
  });
  const Dataset ds = read(root);
  const Problem p =
      problem_at(ds, "vehicle-side/calib/lidar_to_novatel/000000.json", "transform.rotation");
  EXPECT_NE(p.message.find("determinant -1"), std::string::npos) << p.message;
  EXPECT_NEAR(ds.vehicle[0].calib.lidar_to_novatel.R.determinant(), 1.0, 1e-12);
}

TEST_F(SpdReader, PathsEscapingTheSideFolderAreReportedAndNotOpened) {
  const fs::path root = write();
  edit_json(root / "vehicle-side/data_info.json", [](ojson& j) {
    j[0]["image_path"] = "../../etc/passwd";
    j[1]["calib_lidar_to_camera_path"] = "/etc/passwd";
    j[2]["label_lidar_std_path"] = "label/../../vehicle-side/label/lidar/000002.json";
    j[2]["label_camera_std_path"] = "./label/../label/camera/000002.json";  // stays inside: fine
  });
  const Dataset ds = read(root);
  ASSERT_EQ(ds.problems.size(), 3u) << describe(ds.problems);
  const std::string info = "vehicle-side/data_info.json";
  EXPECT_NE(problem_at(ds, info, "[0].image_path", false).message.find("leaves the side folder"),
            std::string::npos);
  EXPECT_NE(
      problem_at(ds, info, "[1].calib_lidar_to_camera_path", false).message.find("absolute path"),
      std::string::npos);
  problem_at(ds, info, "[2].label_lidar_std_path", false);
  EXPECT_FALSE(ds.vehicle[0].image_present);
  EXPECT_TRUE(ds.vehicle[2].labels_lidar.empty());  // never opened
  expect_labels_eq(ds.vehicle[2].labels_camera, written_.vehicle[2].labels_camera);
  // The identity default stays where the file was not read.
  EXPECT_EQ(ds.vehicle[1].calib.lidar_to_camera.t, Eigen::Vector3d::Zero());
}

TEST_F(SpdReader, DuplicateFrameIdsAreReportedPerSide) {
  const fs::path root = write();
  edit_json(root / "vehicle-side/data_info.json", [](ojson& j) { j.push_back(j[1]); });
  edit_json(root / "infrastructure-side/data_info.json", [](ojson& j) { j.push_back(j[0]); });
  const Dataset ds = read(root);
  ASSERT_EQ(ds.problems.size(), 2u) << describe(ds.problems);
  const Problem v = problem_at(ds, "vehicle-side/data_info.json", "[3].frame_id", false);
  EXPECT_NE(v.message.find("duplicate frame id \"000001\" (first at [1])"), std::string::npos)
      << v.message;
  problem_at(ds, "infrastructure-side/data_info.json", "[3].frame_id", false);
  EXPECT_EQ(ds.vehicle.size(), 4u);  // counts stay what the file says
  EXPECT_EQ(ds.vehicle_index.at("000001"), 1u);
}

TEST_F(SpdReader, DuplicateVehicleFrameInCooperativeIsReported) {
  const fs::path root = write();
  edit_json(root / "cooperative/data_info.json", [](ojson& j) { j.push_back(j[0]); });
  const Dataset ds = read(root);
  const Problem p = problem_at(ds, "cooperative/data_info.json", "[3].vehicle_frame");
  EXPECT_NE(p.message.find("duplicate vehicle_frame"), std::string::npos) << p.message;
  EXPECT_EQ(ds.coop.size(), 4u);
}

TEST_F(SpdReader, PairNamingMissingFramesIsReported) {
  Dataset bad = written_;
  bad.coop[0].vehicle_frame = "999999";
  bad.coop[1].infrastructure_frame = "999999";
  const Dataset ds = read(write(bad, "tree"));
  ASSERT_EQ(ds.problems.size(), 2u) << describe(ds.problems);
  const Problem v = problem_at(ds, "cooperative/data_info.json", "[0].vehicle_frame", false);
  EXPECT_NE(v.message.find("\"999999\", which vehicle-side/data_info.json does not list"),
            std::string::npos)
      << v.message;
  problem_at(ds, "cooperative/data_info.json", "[1].infrastructure_frame", false);
}

TEST_F(SpdReader, SequenceMismatchesAreReported) {
  const fs::path root = write();
  edit_json(root / "cooperative/data_info.json", [](ojson& j) {
    j[0]["infrastructure_sequence"] = "0001";  // differs from vehicle_sequence (and the frame's)
    j[1]["vehicle_sequence"] = "0002";         // differs from the vehicle frame's sequence_id
    j[1]["infrastructure_sequence"] = "0002";
  });
  const Dataset ds = read(root);
  const std::string coop = "cooperative/data_info.json";
  std::vector<std::string> fields;
  for (const auto& p : ds.problems) {
    EXPECT_EQ(p.file, coop);
    fields.push_back(p.field);
  }
  // Pair 0: vehicle_sequence != infrastructure_sequence, and the infra frame's sequence is 0000.
  // Pair 1: both sides disagree with their frames' sequence_id.
  EXPECT_EQ(fields,
            (std::vector<std::string>{"[0].infrastructure_sequence", "[0].infrastructure_sequence",
                                      "[1].vehicle_sequence", "[1].infrastructure_sequence"}))
      << describe(ds.problems);
  EXPECT_NE(ds.problems[0].message.find("expected the vehicle_sequence \"0000\", found \"0001\""),
            std::string::npos);
  EXPECT_NE(ds.problems[2].message.find("the sequence_id of vehicle frame"), std::string::npos);
}

TEST_F(SpdReader, MissingFilesAreReportedByPath) {
  const fs::path root = write();
  fs::remove(root / "vehicle-side/label/camera/000002.json");
  fs::remove(root / "cooperative/label/000001.json");
  fs::remove(root / "infrastructure-side/calib/virtuallidar_to_world/000011.json");
  const Dataset ds = read(root);
  ASSERT_EQ(ds.problems.size(), 3u) << describe(ds.problems);
  // Frame order: vehicle frames, then infrastructure frames, then pairs.
  EXPECT_EQ(ds.problems[0].file, "vehicle-side/label/camera/000002.json");
  EXPECT_EQ(ds.problems[1].file, "infrastructure-side/calib/virtuallidar_to_world/000011.json");
  EXPECT_EQ(ds.problems[2].file, "cooperative/label/000001.json");
  for (const auto& p : ds.problems) {
    EXPECT_EQ(p.field, "");
    EXPECT_EQ(p.message, "missing file");
  }
  EXPECT_EQ(ds.coop.size(), 3u);
}

TEST_F(SpdReader, MissingDataInfoAndWrongTopLevel) {
  const fs::path root = write();
  fs::remove(root / "infrastructure-side/data_info.json");
  write_text_file(root / "cooperative/data_info.json", "{\"vehicle_frame\": \"000000\"}");
  const Dataset ds = read(root);
  ASSERT_EQ(ds.problems.size(), 2u) << describe(ds.problems);
  EXPECT_EQ(ds.problems[0].file, "infrastructure-side/data_info.json");
  EXPECT_EQ(ds.problems[0].message, "missing file");
  EXPECT_EQ(ds.problems[1].file, "cooperative/data_info.json");
  EXPECT_NE(ds.problems[1].message.find("expected an array of frame records, found an object"),
            std::string::npos);
  EXPECT_EQ(ds.vehicle.size(), 3u);
  EXPECT_TRUE(ds.infra.empty());
}

TEST_F(SpdReader, NaNLiteralIsMalformedJsonLocatedAtItsField) {
  const fs::path root = write();
  // make_label(0) has x = 27.5; the writer prints it as 27.5.
  edit_text(root / "vehicle-side/label/lidar/000000.json", "\"x\":27.5", "\"x\":NaN");
  const Dataset ds = read(root);
  const Problem p = problem_at(ds, "vehicle-side/label/lidar/000000.json", "[0].3d_location.x");
  EXPECT_NE(p.message.find("malformed JSON"), std::string::npos) << p.message;
}

TEST_F(SpdReader, OverflowingNumberIsRejectedAtItsField) {
  const fs::path root = write();
  edit_text(root / "infrastructure-side/label/virtuallidar/000011.json",
            "\"rotation\":", "\"rotation\":1e999,\"r\":");
  const Dataset ds = read(root);
  const Problem p =
      problem_at(ds, "infrastructure-side/label/virtuallidar/000011.json", "[0].rotation");
  EXPECT_NE(p.message.find("number overflow"), std::string::npos) << p.message;
}

TEST_F(SpdReader, QuotedNaNIsAWrongType) {
  const fs::path root = write();
  edit_json(root / "vehicle-side/calib/novatel_to_world/000001.json",
            [](ojson& j) { j["translation"][1][0] = "NaN"; });
  const Dataset ds = read(root);
  const Problem p =
      problem_at(ds, "vehicle-side/calib/novatel_to_world/000001.json", "translation[1][0]");
  EXPECT_NE(p.message.find("expected a number, found a string \"NaN\""), std::string::npos)
      << p.message;
}

TEST_F(SpdReader, WrongTypesAndMissingKeysNameTheirField) {
  const fs::path root = write();
  edit_json(root / "vehicle-side/data_info.json", [](ojson& j) {
    j[1]["frame_id"] = 1;  // ids are strings
    j[2].erase("sequence_id");
    j[0]["num_frames"] = "three";
    j[0]["image_timestamp"] = 1.5e15;  // a float is not a microsecond timestamp
  });
  edit_json(root / "infrastructure-side/calib/camera_intrinsic/000012.json",
            [](ojson& j) { j.erase("cam_K"); });
  edit_json(root / "infrastructure-side/calib/virtuallidar_to_camera/000010.json", [](ojson& j) {
    j["translation"] = {1.0, 2.0, 3.0, 4.0};
  });
  const Dataset ds = read(root);
  const std::string info = "vehicle-side/data_info.json";
  EXPECT_NE(problem_at(ds, info, "[1].frame_id", false)
                .message.find("expected a string, found an integer 1"),
            std::string::npos);
  EXPECT_EQ(problem_at(ds, info, "[2].sequence_id", false).message, "required key missing");
  EXPECT_NE(problem_at(ds, info, "[0].num_frames", false).message.find("found a string \"three\""),
            std::string::npos);
  problem_at(ds, info, "[0].image_timestamp", false);
  EXPECT_NE(problem_at(ds, "infrastructure-side/calib/camera_intrinsic/000012.json", "cam_K", false)
                .message.find("required key missing"),
            std::string::npos);
  EXPECT_NE(problem_at(ds, "infrastructure-side/calib/virtuallidar_to_camera/000010.json",
                       "translation", false)
                .message.find("found an array of 4"),
            std::string::npos);
  // Plus the one consequence: pair 1 names vehicle frame "000001", whose id could not be read.
  EXPECT_NE(problem_at(ds, "cooperative/data_info.json", "[1].vehicle_frame", false)
                .message.find("does not list"),
            std::string::npos);
  EXPECT_EQ(ds.problems.size(), 7u) << describe(ds.problems);
  EXPECT_EQ(ds.vehicle.size(), 3u);
  EXPECT_EQ(ds.vehicle[1].frame_id, "");  // not indexed
  EXPECT_EQ(ds.vehicle_index.size(), 2u);
}

TEST_F(SpdReader, UnknownClassAndFromSideAreReported) {
  const fs::path root = write();
  edit_json(root / "infrastructure-side/label/camera/000010.json",
            [](ojson& j) { j[0]["type"] = "Spaceship"; });
  edit_json(root / "cooperative/label/000002.json", [](ojson& j) { j[2]["from_side"] = "both"; });
  const Dataset ds = read(root);
  ASSERT_EQ(ds.problems.size(), 2u) << describe(ds.problems);
  EXPECT_NE(problem_at(ds, "infrastructure-side/label/camera/000010.json", "[0].type", false)
                .message.find("unknown class \"Spaceship\""),
            std::string::npos);
  EXPECT_NE(problem_at(ds, "cooperative/label/000002.json", "[2].from_side", false)
                .message.find("unknown from_side \"both\""),
            std::string::npos);
  EXPECT_TRUE(ds.infra[0].labels_camera.empty());
  EXPECT_EQ(ds.coop[2].labels.size(), 2u);
}

TEST_F(SpdReader, GarbageNeverCrashes) {
  const fs::path root = write();
  write_text_file(root / "vehicle-side/label/lidar/000000.json", "");
  write_text_file(root / "vehicle-side/label/lidar/000001.json", std::string("\x00\xff\xfe{[", 5));
  write_text_file(root / "vehicle-side/label/lidar/000002.json", "[1, \"x\", null, [], {}]");
  fs::remove(root / "vehicle-side/calib/camera_intrinsic/000000.json");
  fs::create_directories(root / "vehicle-side/calib/camera_intrinsic/000000.json");  // a directory
  write_text_file(root / "vehicle-side/calib/lidar_to_novatel/000001.json", "{\"transform\": 3}");
  write_text_file(root / "vehicle-side/calib/novatel_to_world/000002.json",
                  "{\"rotation\": [[1,0,0],[0,1],[0,0,1]], \"translation\": [[1],[2],3]}");
  write_text_file(root / "infrastructure-side/data_info.json", "[1, [], \"x\"]");
  const Dataset ds = read(root);
  EXPECT_GE(ds.problems.size(), 10u) << describe(ds.problems);
  for (const auto& p : ds.problems) EXPECT_FALSE(p.message.empty());
  EXPECT_EQ(ds.vehicle.size(), 3u);
  EXPECT_TRUE(ds.infra.empty());
  // Every problem names a file relative to the root.
  for (const auto& p : ds.problems) EXPECT_NE(p.file.front(), '/') << p.file;
}

// ---------------------------------------------------------------------------------------------
// Determinism and the transform chain

TEST_F(SpdReader, ThreadCountChangesNeitherRecordsNorProblems) {
  const Dataset big = make_dataset(40, 37);
  const fs::path root = write(big, "big");
  // A spread of defects so problems come from many frames on every thread.
  for (int i = 0; i < 40; i += 3)
    edit_json(root / ("vehicle-side/label/lidar/" + six(i) + ".json"),
              [](ojson& j) { j[0]["3d_dimensions"]["h"] = "tall"; });
  for (int i = 1; i < 37; i += 5)
    fs::remove(root / ("infrastructure-side/label/camera/" + six(10 + i) + ".json"));
  for (int i = 2; i < 37; i += 4)
    edit_json(root / ("cooperative/label/" + six(i) + ".json"),
              [](ojson& j) { j[1]["type"] = "Ufo"; });
  edit_json(root / "cooperative/data_info.json",
            [](ojson& j) { j[5]["vehicle_frame"] = "999999"; });

  const Dataset one = read(root, 1);
  ASSERT_GT(one.problems.size(), 20u);
  for (int threads : {2, 3, 8}) {
    SCOPED_TRACE("threads " + std::to_string(threads));
    const Dataset many = read(root, threads);
    ASSERT_EQ(many.problems.size(), one.problems.size());
    for (size_t i = 0; i < one.problems.size(); ++i) {
      EXPECT_EQ(many.problems[i].file, one.problems[i].file);
      EXPECT_EQ(many.problems[i].field, one.problems[i].field);
      EXPECT_EQ(many.problems[i].message, one.problems[i].message);
    }
    expect_dataset_eq(many, one, 0.0);
  }
}

TEST_F(SpdReader, InfraToVehicleChainMatchesHandComputation) {
  const Dataset ds = read(write());
  ASSERT_TRUE(ds.problems.empty()) << describe(ds.problems);
  const CoopPair& pair = ds.coop[1];
  const VehicleFrame& veh = *ds.find_vehicle(pair.vehicle_frame);
  const InfraFrame& inf = *ds.find_infra(pair.infrastructure_frame);
  const Eigen::Vector3d p_inf = inf.labels_virtuallidar[0].center;

  // By hand (format spec §3.4-3.5): virtual LiDAR -> world, world -> NovAtel -> vehicle LiDAR,
  // then the offset added in the vehicle LiDAR frame.
  const auto& iw = inf.calib.virtuallidar_to_world;
  const auto& nw = veh.calib.novatel_to_world;
  const auto& ln = veh.calib.lidar_to_novatel;
  const Eigen::Vector3d p_world = iw.R * p_inf + iw.t;
  const Eigen::Vector3d p_novatel = nw.R.transpose() * (p_world - nw.t);
  const Eigen::Vector3d p_lidar = ln.R.transpose() * (p_novatel - ln.t);
  const Eigen::Vector3d expected = p_lidar + Eigen::Vector3d(pair.system_error_offset.delta_x,
                                                             pair.system_error_offset.delta_y, 0);

  const Eigen::Vector3d got =
      infra_lidar_to_vehicle_lidar(inf.calib, veh.calib, pair.system_error_offset) * p_inf;
  EXPECT_LT((got - expected).norm(), 1e-9) << got.transpose() << " vs " << expected.transpose();
  // And back: the vehicle LiDAR -> world chain puts the point (minus the offset) where it was.
  const Eigen::Vector3d back = vehicle_lidar_to_world(veh.calib) * p_lidar;
  EXPECT_LT((back - p_world).norm(), 1e-9);
  EXPECT_LT((ln.R * p_lidar + ln.t - p_novatel).norm(), 1e-9);
}

// ---------------------------------------------------------------------------------------------
// covlm inspect as a subprocess

struct RunResult {
  int exit_code = -1;
  std::string output;
};

RunResult run_covlm(const std::string& args) {
  RunResult r;
  r.output = testing::run_covlm(args, &r.exit_code);
  return r;
}

class InspectCli : public SpdReader {};

TEST_F(InspectCli, GoodTreeExitsZero) {
  const fs::path root = write();
  const RunResult r = run_covlm("inspect --spd '" + root.string() + "' --threads 2");
  EXPECT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("0 problems"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("read in"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("sequences (1)"), std::string::npos) << r.output;
}

TEST_F(InspectCli, BadTreeListsEveryProblemAndExitsOne) {
  const fs::path root = write();
  fs::remove(root / "vehicle-side/label/camera/000002.json");
  edit_json(root / "vehicle-side/data_info.json",
            [](ojson& j) { j[0]["image_path"] = "../../etc/passwd"; });
  edit_json(root / "cooperative/data_info.json",
            [](ojson& j) { j[2]["vehicle_frame"] = "999999"; });
  edit_json(root / "infrastructure-side/label/virtuallidar/000011.json",
            [](ojson& j) { j[1]["alpha"] = "x"; });
  const Dataset ds = read(root);
  // The four defects, plus cooperative/label/999999.json missing.
  ASSERT_EQ(ds.problems.size(), 5u) << describe(ds.problems);

  const RunResult r = run_covlm("inspect --spd '" + root.string() + "'");
  EXPECT_EQ(r.exit_code, 1) << r.output;
  EXPECT_NE(r.output.find("\n5 problems\n"), std::string::npos) << r.output;
  for (const auto& p : ds.problems)
    EXPECT_NE(r.output.find(to_string(p)), std::string::npos) << to_string(p);

  const RunResult j = run_covlm("inspect --json --spd '" + root.string() + "'");
  EXPECT_EQ(j.exit_code, 1) << j.output;
  const ojson doc = ojson::parse(j.output);
  ASSERT_EQ(doc["problems"].size(), 5u);
  EXPECT_EQ(doc["problems"][0]["file"], ds.problems[0].file);
  EXPECT_EQ(doc["problems"][0]["field"], ds.problems[0].field);
  EXPECT_EQ(doc["summary"]["frames"]["vehicle"], 3);
  EXPECT_EQ(doc["summary"]["problems"], 5);
  EXPECT_TRUE(doc["read_seconds"].is_number());
}

TEST_F(InspectCli, UsageErrorsExitTwo) {
  EXPECT_EQ(run_covlm("inspect").exit_code, 2);
  EXPECT_EQ(run_covlm("inspect --spd '" + (dir_ / "does-not-exist").string() + "'").exit_code, 2);
  EXPECT_EQ(run_covlm("inspect --spd '" + dir_.string() + "' --threads many").exit_code, 2);
  EXPECT_EQ(run_covlm("inspect --bogus").exit_code, 2);
  EXPECT_EQ(run_covlm("inspect --help").exit_code, 0);
}

}  // namespace
}  // namespace covlm::spd
