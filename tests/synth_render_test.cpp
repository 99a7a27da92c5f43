#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <numbers>
#include <regex>
#include <set>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "builder/spd/transforms.h"
#include "builder/synth/map_json.h"
#include "builder/synth/pcd.h"
#include "builder/synth/render.h"

namespace covlm::synth {
namespace {

constexpr double kCameraS = 60.0;  // the test camera stands on arm 0, 60 m from the centre
constexpr double kLaneD = 1.75;    // in the middle of inbound lane 0

Camera arm_camera(const RoadLayout& L) {
  Camera cam;
  cam.K << 2000, 0, 960, 0, 2000, 540, 0, 0, 1;
  const Eigen::Vector2d xy = arm_point(L, 0, kCameraS, kLaneD);
  cam.world_to_camera =
      world_to_camera_looking({xy.x(), xy.y(), 1.7}, arm_yaw(L, 0) + std::numbers::pi, 0.0);
  return cam;
}

// A car on arm 0 at distance s from the centre, lateral offset d, heading inbound.
RenderObject car_at(const RoadLayout& L, double s, double d, int seed = 3) {
  RenderObject o;
  const Eigen::Vector2d xy = arm_point(L, 0, s, d);
  o.center_world = {xy.x(), xy.y(), o.h / 2};
  o.yaw_world = arm_yaw(L, 0) + std::numbers::pi;
  o.colour_seed = seed;
  return o;
}

std::optional<spd::Box2D> box_of(const Camera& cam, const RenderObject& o) {
  spd::Intrinsics k;
  k.K = cam.K;
  spd::Label label;
  label.center = o.center_world;
  label.l = o.l;
  label.w = o.w;
  label.h = o.h;
  label.yaw = o.yaw_world;
  return spd::project_box(k, cam.world_to_camera, label);  // the world plays the LiDAR frame
}

cv::Mat changed(const cv::Mat& a, const cv::Mat& b) {
  cv::Mat diff, mask;
  cv::absdiff(a, b, diff);
  cv::transform(diff, mask, cv::Matx13f(1, 1, 1));  // sum of channels
  return mask > 0;
}

bool same_bytes(const cv::Mat& a, const cv::Mat& b) {
  return a.size() == b.size() && a.type() == b.type() && a.isContinuous() && b.isContinuous() &&
         std::memcmp(a.data, b.data, a.total() * a.elemSize()) == 0;
}

TEST(SynthRender, CarIsDrawnWhereItsLabelBoxProjects) {
  const RoadLayout L;
  const Camera cam = arm_camera(L);
  const RenderObject car = car_at(L, 45.0, kLaneD);
  const cv::Mat empty = render_view(L, {}, cam);
  const cv::Mat with = render_view(L, {car}, cam);
  ASSERT_EQ(with.type(), CV_8UC3);
  ASSERT_EQ(with.cols, 1920);
  ASSERT_EQ(with.rows, 1080);

  const auto box = box_of(cam, car);
  ASSERT_TRUE(box.has_value());
  const cv::Mat mask = changed(empty, with);
  const cv::Rect drawn = cv::boundingRect(mask);
  // The changed pixels span the label box, give or take the anti-aliased rim.
  EXPECT_NEAR(drawn.x, box->xmin, 2.0);
  EXPECT_NEAR(drawn.y, box->ymin, 2.0);
  EXPECT_NEAR(drawn.x + drawn.width - 1, box->xmax, 2.0);
  EXPECT_NEAR(drawn.y + drawn.height - 1, box->ymax, 2.0);
  // Seen from behind, the car fills most of its box.
  const cv::Rect inside(static_cast<int>(std::ceil(box->xmin)), static_cast<int>(std::ceil(box->ymin)),
                        static_cast<int>(box->xmax - box->xmin), static_cast<int>(box->ymax - box->ymin));
  EXPECT_GT(cv::countNonZero(mask(inside)), 0.8 * inside.area());
}

TEST(SynthRender, SameInputsGiveSameBytesAlsoAcrossThreads) {
  const RoadLayout L;
  const Camera cam = arm_camera(L);
  std::vector<RenderObject> objects;
  for (int c = 0; c < spd::kNumClasses; ++c) {
    RenderObject o = car_at(L, 25.0 + 6.0 * c, c % 2 ? 5.25 : -1.75, c);
    o.type = static_cast<spd::ObjectClass>(c);
    objects.push_back(o);
  }
  const cv::Mat a = render_view(L, objects, cam, 1.0);
  const cv::Mat b = render_view(L, objects, cam, 1.0);
  EXPECT_TRUE(same_bytes(a, b));
  cv::Mat c, d;
  std::thread t1([&] { c = render_view(L, objects, cam, 1.0); });
  std::thread t2([&] { d = render_view(L, objects, cam, 1.0); });
  t1.join();
  t2.join();
  EXPECT_TRUE(same_bytes(a, c));
  EXPECT_TRUE(same_bytes(a, d));
  EXPECT_FALSE(same_bytes(a, render_view(L, objects, cam, 0.0)));  // the signals change colour
}

TEST(SynthRender, SkyAboveGroundBelowWithTheGroundStraddlingTheCamera) {
  const RoadLayout L;
  const Camera cam = arm_camera(L);
  const cv::Mat img = render_view(L, {}, cam);
  const cv::Vec3b sky = img.at<cv::Vec3b>(5, 960);
  const cv::Vec3b road = img.at<cv::Vec3b>(1075, 960);
  EXPECT_GT(sky[0], sky[2]);  // bluish
  EXPECT_NEAR(road[0], 78, 3);  // asphalt right under the camera
  EXPECT_NEAR(road[2], 82, 3);
}

TEST(SynthRender, ObjectBehindCameraChangesNothing) {
  const RoadLayout L;
  const Camera cam = arm_camera(L);
  const cv::Mat empty = render_view(L, {}, cam);
  EXPECT_TRUE(same_bytes(empty, render_view(L, {car_at(L, kCameraS + 10.0, kLaneD)}, cam)));
  RenderObject broken = car_at(L, 40.0, kLaneD);
  broken.center_world.x() = std::nan("");
  EXPECT_TRUE(same_bytes(empty, render_view(L, {broken}, cam)));
}

TEST(SynthRender, ExtremeViewingAnglesStayWellFormed) {
  const RoadLayout L;
  Camera cam = arm_camera(L);
  const Eigen::Vector3d pos(L.center.x() + 3.0, L.center.y() - 2.0, 6.5);
  for (double pitch : {-0.5, 0.0, 0.26, 1.2, std::numbers::pi / 2}) {
    cam.world_to_camera = world_to_camera_looking(pos, 2.3, pitch);
    const cv::Mat img = render_view(L, {car_at(L, 5.0, kLaneD)}, cam);
    ASSERT_EQ(img.rows, 1080);
    if (pitch > 1.0) {  // looking (almost) straight down: no sky in the corners
      const cv::Vec3b corner = img.at<cv::Vec3b>(0, 0);
      EXPECT_LT(corner[0], 200) << pitch;
    }
  }
}

TEST(SynthRender, BoxCrossingTheCameraPlaneDrawsOnlyItsVisiblePart) {
  const RoadLayout L;
  const Camera cam = arm_camera(L);
  // A bus in the lane to the camera's right, reaching from 1 m behind the camera to 11 m ahead.
  RenderObject bus = car_at(L, kCameraS - 5.0, kLaneD + 3.5);
  bus.type = spd::ObjectClass::Bus;
  bus.l = 12.0;
  bus.w = 2.5;
  bus.h = 3.2;
  bus.center_world.z() = bus.h / 2;
  const cv::Mat mask = changed(render_view(L, {}, cam), render_view(L, {bus}, cam));
  // Its near side is 2.25 m right of the camera, so nothing lands left of column
  // 960 + 2000 * 2.25 / 11; unclipped, the corners behind the camera would mirror to the left.
  EXPECT_GT(cv::countNonZero(mask), 10000);
  EXPECT_EQ(cv::countNonZero(mask.colRange(0, 1350)), 0);
}

TEST(SynthRender, NearerObjectPaintsOverFartherOne) {
  const RoadLayout L;
  const Camera cam = arm_camera(L);
  const RenderObject near_car = car_at(L, 40.0, kLaneD, 9);   // 20 m ahead
  const RenderObject far_car = car_at(L, 30.0, kLaneD, 10);   // 30 m ahead, behind it
  const cv::Mat both = render_view(L, {near_car, far_car}, cam);
  EXPECT_TRUE(same_bytes(both, render_view(L, {far_car, near_car}, cam)));
  const cv::Mat near_only = render_view(L, {near_car}, cam);
  const cv::Mat far_only = render_view(L, {far_car}, cam);
  // Where the two overlap (the centre of the near car's picture), the near car wins.
  const auto nb = box_of(cam, near_car);
  const auto fb = box_of(cam, far_car);
  ASSERT_TRUE(nb && fb);
  const int u = static_cast<int>(0.5 * (nb->xmin + nb->xmax));
  const int v = static_cast<int>(0.5 * (fb->ymin + fb->ymax));
  ASSERT_GT(v, nb->ymin);
  ASSERT_LT(v, fb->ymax);
  EXPECT_EQ(both.at<cv::Vec3b>(v, u), near_only.at<cv::Vec3b>(v, u));
  EXPECT_NE(both.at<cv::Vec3b>(v, u), far_only.at<cv::Vec3b>(v, u));
}

TEST(SynthPcd, BinaryRoundTrip) {
  std::vector<Eigen::Vector4f> pts;
  for (int i = 0; i < 1000; ++i)
    pts.emplace_back(0.37f * static_cast<float>(i) - 120.0f, -0.011f * static_cast<float>(i * i),
                     static_cast<float>(i % 7) - 2.5f, static_cast<float>(i % 256));
  const std::string bytes = pcd_bytes(pts);
  const std::string header =
      "# .PCD v0.7 - Point Cloud Data file format\nVERSION .7\nFIELDS x y z intensity\n"
      "SIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\nWIDTH 1000\nHEIGHT 1\n"
      "VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 1000\nDATA binary\n";
  ASSERT_EQ(bytes.substr(0, header.size()), header);
  EXPECT_EQ(bytes.size(), header.size() + 16 * pts.size());
  // Little-endian float32: 1.0f is 00 00 80 3f.
  const std::string one = pcd_bytes({Eigen::Vector4f(1, 0, 0, 0)});
  EXPECT_EQ(one.substr(one.size() - 16, 4), std::string("\x00\x00\x80\x3f", 4));

  const std::vector<Eigen::Vector4f> back = parse_pcd(bytes);
  ASSERT_EQ(back.size(), pts.size());
  for (size_t i = 0; i < pts.size(); ++i) EXPECT_EQ(back[i], pts[i]) << i;
  EXPECT_TRUE(parse_pcd(pcd_bytes({})).empty());
}

TEST(SynthPcd, AsciiAndOtherFieldOrdersParse) {
  const std::string ascii =
      "VERSION 0.7\nFIELDS intensity x y z\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\n"
      "WIDTH 2\nHEIGHT 1\nPOINTS 2\nDATA ascii\n7 1 2 3\n9 -4 5.5 6\n";
  const auto pts = parse_pcd(ascii);
  ASSERT_EQ(pts.size(), 2u);
  EXPECT_EQ(pts[1], Eigen::Vector4f(-4, 5.5f, 6, 9));
}

TEST(SynthPcd, BadHeadersThrowWithAReason) {
  const auto message = [](const std::string& bytes) {
    try {
      parse_pcd(bytes);
    } catch (const std::runtime_error& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  const std::string good = pcd_bytes({Eigen::Vector4f(1, 2, 3, 4)});
  std::string compressed = good;
  compressed.replace(compressed.find("DATA binary"), 11, "DATA binary_compressed");
  EXPECT_NE(message(compressed).find("binary_compressed"), std::string::npos);
  std::string doubles = good;
  doubles.replace(doubles.find("SIZE 4 4 4 4"), 12, "SIZE 8 8 8 8");
  EXPECT_NE(message(doubles).find("float32"), std::string::npos);
  EXPECT_NE(message("FIELDS x y z\n").find("DATA"), std::string::npos);
  EXPECT_NE(message(good.substr(0, good.size() - 3)).find("fewer"), std::string::npos);
  EXPECT_NE(message("hello world\nDATA binary\n").find("hello world"), std::string::npos);
}

int expected_lanes(const RoadLayout& L) {
  // Per arm: inbound and outbound lanes; per approach: one straight per lane, one left, one right.
  return 4 * 2 * L.lanes_per_direction + 4 * (L.lanes_per_direction + 2);
}

TEST(SynthMap, ParsesWithLanesJunctionAndCrosswalks) {
  for (int lanes : {2, 3}) {
    RoadLayout L;
    L.lanes_per_direction = lanes;
    const std::string text = map_json(L);
    EXPECT_EQ(text, map_json(L));  // deterministic
    const nlohmann::json j = nlohmann::json::parse(text);
    ASSERT_TRUE(j.contains("LANE") && j.contains("JUNCTION") && j.contains("CROSSWALK"));
    EXPECT_EQ(static_cast<int>(j["LANE"].size()), expected_lanes(L));
    EXPECT_EQ(j["CROSSWALK"].size(), 4u);
    ASSERT_EQ(j["JUNCTION"].size(), 1u);
    EXPECT_EQ(j["JUNCTION"].begin().value()["polygon"].size(), 8u);

    std::set<std::string> ids;
    for (const auto& [id, lane] : j["LANE"].items()) ids.insert(id);
    int left_turns = 0, junction_lanes = 0;
    for (const auto& [id, lane] : j["LANE"].items()) {
      for (const char* key : {"left_boundary", "right_boundary", "centerline", "lane_type",
                              "has_traffic_control", "turn_direction", "is_intersection",
                              "l_neighbor_id", "r_neighbor_id", "predecessors", "successors"})
        ASSERT_TRUE(lane.contains(key)) << id << " lacks " << key;
      EXPECT_EQ(lane["lane_type"], "CITY_DRIVING");
      EXPECT_EQ(lane["centerline"].size(), lane["left_boundary"].size());
      for (const char* key : {"predecessors", "successors"})
        for (const auto& other : lane[key]) EXPECT_TRUE(ids.count(other.get<std::string>())) << id;
      for (const char* key : {"l_neighbor_id", "r_neighbor_id"})
        if (!lane[key].is_null()) {
          EXPECT_TRUE(ids.count(lane[key].get<std::string>())) << id;
        }
      left_turns += lane["turn_direction"] == "LEFT";
      junction_lanes += lane["is_intersection"].get<bool>();
    }
    EXPECT_EQ(left_turns, 4);
    EXPECT_EQ(junction_lanes, 4 * (lanes + 2));
  }
}

TEST(SynthMap, PointStringsHaveTheFixedWidthThatMapsMergeSlices) {
  const RoadLayout L;
  const nlohmann::json j = nlohmann::json::parse(map_json(L));
  const std::regex form(R"(\( *-?[0-9]+\.[0-9]+, +-?[0-9]+\.[0-9]+\))");
  const auto check = [&](const nlohmann::json& list) {
    for (const auto& p : list) {
      const std::string s = p.get<std::string>();
      ASSERT_TRUE(std::regex_match(s, form)) << s;
      // The robust reading (split on ", ") and maps_merge.py's slices pt[1:14], pt[-15:-1] agree.
      const size_t comma = s.find(", ");
      const double x = std::stod(s.substr(1, comma - 1));
      const double y = std::stod(s.substr(comma + 2, s.size() - comma - 3));
      EXPECT_EQ(std::stod(s.substr(1, 13)), x) << s;
      EXPECT_EQ(std::stod(s.substr(s.size() - 15, 14)), y) << s;
      EXPECT_GT(x, L.center.x() - 200);
      EXPECT_LT(y, L.center.y() + 200);
    }
  };
  for (const auto& [id, lane] : j["LANE"].items()) {
    check(lane["centerline"]);
    check(lane["left_boundary"]);
    check(lane["right_boundary"]);
  }
  for (const auto& [id, cw] : j["CROSSWALK"].items()) check(cw["polygon"]);
  EXPECT_EQ(map_point_string(2612.345678, 1700.0), "(2612.34567800, 1700.00000000)");
  EXPECT_EQ(map_point_string(-5.5, 123456.25).size(), 30u);
}

}  // namespace
}  // namespace covlm::synth
