// The annotated views (builder/layers/annotated_views.h) on real JPEGs and label geometry: boxes
// at their resized positions, labels inside the image and legible, objects behind the camera not
// drawn, roadside-only objects on the roadside view only, the blank image black, whole-file checks
// of the source JPEGs.
#include "builder/layers/annotated_views.h"

#include <gtest/gtest.h>

#include <fstream>
#include <opencv2/imgcodecs.hpp>

#include "builder/rules.h"
#include "builder/paths.h"
#include "builder/util/sha256.h"
#include "tests/fixtures.h"

namespace covlm {
namespace {

namespace fs = std::filesystem;
using views::ViewBox;

const ViewRules& view_rules() {
  static const ViewRules r = load_rules(default_rules_path()).views;
  return r;
}

// Camera looking along LiDAR +x (x right = -y_lidar, y down = -z_lidar, z forward = x_lidar).
views::SideFiles camera_side() {
  views::SideFiles s;
  s.intrinsics.K << 1000, 0, 960, 0, 1000, 540, 0, 0, 1;
  s.lidar_to_camera.A << 0, -1, 0, 0, 0, -1, 1, 0, 0;
  return s;
}

spd::Label lidar_label(const std::string& token, double x, double y) {
  spd::Label l;
  l.token = token;
  l.track_id = "track-" + token;
  l.center = {x, y, 0};
  l.l = 4;
  l.w = 2;
  l.h = 1.5;
  return l;
}

TEST(AnnotatedViews, BudgetSizeIsSmartResize) {
  EXPECT_EQ(views::budget_size({1920, 1080}, view_rules()), cv::Size(1344, 768));
  const cv::Size s = views::budget_size({1000, 700}, view_rules());
  EXPECT_EQ(s.width % 32, 0);
  EXPECT_EQ(s.height % 32, 0);
  EXPECT_LE(static_cast<int64_t>(s.width) * s.height, view_rules().pixel_budget);
}

TEST(AnnotatedViews, BoxDrawnAtItsResizedPositionWithALegibleLabelAbove) {
  const cv::Mat src(1080, 1920, CV_8UC3, cv::Scalar(40, 40, 40));
  std::vector<views::DrawnBox> drawn;
  const cv::Mat out = views::draw_annotated_view(src, {{"O7", cv::Rect2d(400, 300, 300, 150), "O7 12.5 m"}}, view_rules(), &drawn);
  ASSERT_EQ(out.size(), cv::Size(1344, 768));
  ASSERT_EQ(drawn.size(), 1u);
  const double sx = 1344.0 / 1920, sy = 768.0 / 1080;
  const cv::Rect r = drawn[0].box;
  EXPECT_NEAR(r.x, 400 * sx, 1);
  EXPECT_NEAR(r.y, 300 * sy, 1);
  EXPECT_NEAR(r.x + r.width, 700 * sx, 1);
  EXPECT_NEAR(r.y + r.height, 450 * sy, 1);
  // The box's left edge is drawn in the one colour (yellow, BGR 0 255 255), 2 px wide.
  const cv::Vec3b edge = out.at<cv::Vec3b>(r.y + r.height / 2, r.x);
  EXPECT_LT(edge[0], 30);
  EXPECT_GT(edge[1], 220);
  EXPECT_GT(edge[2], 220);
  const cv::Vec3b inside = out.at<cv::Vec3b>(r.y + r.height / 2, r.x + 5);
  EXPECT_EQ(inside, cv::Vec3b(40, 40, 40));
  // The label sits on the top-left corner, above the box, and its text is at least 16 px tall.
  const cv::Rect l = drawn[0].label;
  EXPECT_EQ(l.x, r.x);
  EXPECT_EQ(l.y + l.height, r.y);
  EXPECT_GE(l.height - 6, view_rules().min_text_height_px);
}

TEST(AnnotatedViews, LabelsStayInsideTheImage) {
  const cv::Mat src(1080, 1920, CV_8UC3, cv::Scalar(0, 0, 0));
  std::vector<views::DrawnBox> drawn;
  views::draw_annotated_view(src, {{"O12", cv::Rect2d(1900, 0, 20, 50), ""}, {"O3", cv::Rect2d(-50, -20, 100, 100), ""}},
                             view_rules(), &drawn);
  ASSERT_EQ(drawn.size(), 2u);
  const cv::Rect image(0, 0, 1344, 768);
  for (const auto& d : drawn) {
    EXPECT_EQ((d.label & image), d.label) << d.token;
    EXPECT_EQ((d.box & image), d.box) << d.token;
  }
}

TEST(AnnotatedViews, CameraLabelBoxFirstThenProjectionAndNothingBehindTheCamera) {
  views::SideFiles s = camera_side();
  s.lidar_labels["a"] = lidar_label("a", 20, 0);
  s.lidar_labels["b"] = lidar_label("b", -10, 0);  // behind the camera
  s.lidar_labels["c"] = lidar_label("c", 30, 2);
  spd::Label cam = lidar_label("cam-a", 20, 0);
  cam.track_id = "track-a";  // the camera label of "a": another token, the same track
  cam.box2d = {100, 200, 300, 400};
  s.camera_labels.push_back(cam);
  const cv::Size size(1920, 1080);
  const auto a = views::label_box(s, "a", size);
  ASSERT_TRUE(a);
  EXPECT_EQ(*a, cv::Rect2d(100, 200, 200, 200));
  EXPECT_FALSE(views::label_box(s, "b", size));
  const auto c = views::label_box(s, "c", size);  // no camera label: the projected 3D box
  ASSERT_TRUE(c);
  // Centre at 30 m forward, 2 m left: u = 960 - 1000 * 2 / 30.
  EXPECT_NEAR(c->x + c->width / 2, 960 - 1000.0 * 2 / 30, 5);
  EXPECT_NEAR(c->y + c->height / 2, 540, 5);
  EXPECT_FALSE(views::label_box(s, "missing", size));
}

TEST(AnnotatedViews, ObjectsAreDrawnOnTheViewsThatSeeThem) {
  views::SideFiles s = camera_side();
  s.lidar_labels["e"] = lidar_label("e", 20, 0);
  s.lidar_labels["i"] = lidar_label("i", 25, -3);
  s.lidar_labels["b"] = lidar_label("b", 15, 3);
  const std::vector<views::ViewObject> objects = {
      {"O1", SourceView::EgoOnly, "e", "", 20.0},
      {"O2", SourceView::InfraOnly, "", "i", 25.2},
      {"O3", SourceView::Both, "b", "b", 15.3},
  };
  auto tokens = [](const std::vector<ViewBox>& b) {
    std::vector<std::string> t;
    for (const auto& x : b) t.push_back(x.token);
    return t;
  };
  EXPECT_EQ(tokens(views::view_boxes(objects, s, true, {1920, 1080}, view_rules())), (std::vector<std::string>{"O1", "O3"}));
  const auto road = views::view_boxes(objects, s, false, {1920, 1080}, view_rules());
  EXPECT_EQ(tokens(road), (std::vector<std::string>{"O2", "O3"}));
  // rules-v3 labels read token and catalog distance; v2's the token only.
  EXPECT_EQ(road[0].text, "O2 25.2 m");
  ViewRules v2 = view_rules();
  v2.label_distance = false;
  EXPECT_EQ(views::view_boxes(objects, s, false, {1920, 1080}, v2)[0].text, "O2");
}

TEST(AnnotatedViews, BlankIsBlackAndEncodingIsDeterministic) {
  const std::string jpg = views::blank_jpeg({1344, 768}, view_rules().jpeg_quality);
  const cv::Mat m = cv::imdecode(std::vector<uchar>(jpg.begin(), jpg.end()), cv::IMREAD_COLOR);
  ASSERT_EQ(m.size(), cv::Size(1344, 768));
  double lo = 0, hi = 0;
  cv::minMaxLoc(m.reshape(1), &lo, &hi);
  EXPECT_EQ(hi, 0.0);
  EXPECT_EQ(jpg, views::blank_jpeg({1344, 768}, view_rules().jpeg_quality));
  cv::Mat noise(300, 400, CV_8UC3);
  cv::randu(noise, 0, 255);
  const cv::Mat a = views::draw_annotated_view(noise, {{"O1", cv::Rect2d(10, 10, 50, 50), ""}}, view_rules());
  EXPECT_EQ(views::encode_jpeg(a, 90), views::encode_jpeg(a.clone(), 90));
}

TEST(AnnotatedViews, TruncatedOrMissingJpegIsAnErrorNamingTheFile) {
  const fs::path dir = testing::temp_dir("views-jpeg");
  cv::Mat img(64, 96, CV_8UC3, cv::Scalar(10, 200, 30));
  const std::string whole = views::encode_jpeg(img, 90);
  std::ofstream(dir / "whole.jpg", std::ios::binary) << whole;
  std::ofstream(dir / "cut.jpg", std::ios::binary) << whole.substr(0, whole.size() / 2);
  EXPECT_EQ(views::decode_jpeg_file(dir / "whole.jpg").size(), img.size());
  for (const char* name : {"cut.jpg", "absent.jpg"}) {
    try {
      views::decode_jpeg_file(dir / name);
      FAIL() << name << " decoded";
    } catch (const std::runtime_error& e) {
      EXPECT_NE(std::string(e.what()).find((dir / name).string()), std::string::npos) << e.what();
    }
  }
}

}  // namespace
}  // namespace covlm
