#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "review/sheet/offscreen.h"
#include "review/sheet/png_writer.h"
#include "review/sheet/sheet.h"

namespace covlm::review {
namespace {

// Through a real JPEG round trip, as the SPD images arrive.
cv::Mat jpeg_round_trip(const cv::Mat& bgr) {
  std::vector<uchar> bytes;
  EXPECT_TRUE(cv::imencode(".jpg", bgr, bytes, {cv::IMWRITE_JPEG_QUALITY, 92}));
  return cv::imdecode(bytes, cv::IMREAD_COLOR);
}

// Gradients in x and y, so a swapped, flipped or shifted panel shows up as a difference.
cv::Mat ego_picture() {
  cv::Mat m(1080, 1920, CV_8UC3);
  for (int y = 0; y < m.rows; ++y)
    for (int x = 0; x < m.cols; ++x)
      m.at<cv::Vec3b>(y, x) = cv::Vec3b(40, static_cast<uchar>(20 + 120 * y / m.rows),
                                        static_cast<uchar>(150 + 100 * x / m.cols));
  return jpeg_round_trip(m);
}

cv::Mat roadside_picture() {
  cv::Mat m(1080, 1920, CV_8UC3);
  for (int y = 0; y < m.rows; ++y)
    for (int x = 0; x < m.cols; ++x)
      m.at<cv::Vec3b>(y, x) = cv::Vec3b(static_cast<uchar>(150 + 100 * y / m.rows),
                                        static_cast<uchar>(30 + 120 * x / m.cols), 40);
  return jpeg_round_trip(m);
}

SheetData annotated_sheet() {
  SheetData d;
  d.item_id = "val_003446/L3/rel_distance_2";
  d.layer = "L3";
  d.status = "pending";
  d.ego.bgr = ego_picture();
  d.ego.key = "ego:val_003446";
  d.roadside.bgr = roadside_picture();
  d.roadside.key = "infra:val_003446";
  d.text = {{"Question", "How far ahead is the white van relative to the ego vehicle?"},
            {"Answer",
             "The van is about 23 m ahead in the adjacent left lane and moving "
             "slowly; it is visible only from the roadside camera."}};
  d.fields = {{"distance_m", "23.4"}, {"position", "front_left"}, {"source", "infra_only"}};
  d.checks = {{"schema", true, ""}, {"object source", false, "answer cites an ego-only view"}};
  d.objects = {{"a1b2c3", "van", 23.4, "front_left", BoxSource::InfraOnly, "moving slowly"},
               {"d4e5f6", "car", 8.1, "front", BoxSource::Both, "going straight"}};
  d.footer = "item 12 / 340 | reviewer ana | 9 pass, 2 reject";
  return d;
}

// One renderer for the whole suite, as a sheets run uses one; skipped with the reason when
// this machine has no EGL at all (any other failure fails the tests).
class SheetRender : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    try {
      renderer_ = std::make_unique<OffscreenRenderer>();
    } catch (const EglUnavailable& e) {
      unavailable_ = e.what();
    }
  }
  static void TearDownTestSuite() { renderer_.reset(); }
  void SetUp() override {
    if (!renderer_) GTEST_SKIP() << "offscreen rendering unavailable: " << unavailable_;
  }

  static OffscreenRenderer& renderer() { return *renderer_; }
  static SheetLayout layout() {
    const OffscreenOptions& o = renderer_->options();
    return sheet_layout(ImVec2(static_cast<float>(o.width), static_cast<float>(o.height)));
  }

  static inline std::unique_ptr<OffscreenRenderer> renderer_;
  static inline std::string unavailable_;
};

cv::Rect pixels(const SheetRect& r) {
  return cv::Rect(static_cast<int>(r.min.x), static_cast<int>(r.min.y), static_cast<int>(r.width()),
                  static_cast<int>(r.height()));
}

// Mean absolute channel difference between the sheet inside `picture` and `source` scaled to
// it, over a grid of sample points kept clear of the picture's edge.
double panel_difference(const cv::Mat& sheet, const SheetRect& picture, const cv::Mat& source) {
  const cv::Rect r = pixels(picture);
  cv::Mat expected;
  cv::resize(source, expected, r.size(), 0, 0, cv::INTER_AREA);
  const cv::Mat shown = sheet(r);
  double sum = 0;
  int n = 0;
  for (int gy = 0; gy < 15; ++gy)
    for (int gx = 0; gx < 25; ++gx) {
      const int x = 4 + gx * (r.width - 8) / 24, y = 4 + gy * (r.height - 8) / 14;
      const cv::Vec3b a = shown.at<cv::Vec3b>(y, x), b = expected.at<cv::Vec3b>(y, x);
      for (int c = 0; c < 3; ++c) sum += std::abs(int{a[c]} - int{b[c]});
      n += 3;
    }
  return sum / n;
}

// Pixels of `region` that differ from `background` by more than a faint anti-aliasing tint.
int ink_pixels(const cv::Mat& sheet, const SheetRect& region, cv::Vec3b background) {
  const cv::Mat roi = sheet(pixels(region));
  int count = 0;
  for (int y = 0; y < roi.rows; ++y)
    for (int x = 0; x < roi.cols; ++x) {
      const cv::Vec3b p = roi.at<cv::Vec3b>(y, x);
      for (int c = 0; c < 3; ++c)
        if (std::abs(int{p[c]} - int{background[c]}) > 12) {
          ++count;
          break;
        }
    }
  return count;
}

// The window background, read from the gutter between the two annotation panels.
cv::Vec3b background_of(const cv::Mat& sheet, const SheetLayout& L) {
  const int x = static_cast<int>((L.text_panel.max.x + L.details_panel.min.x) / 2);
  const int y = static_cast<int>((L.text_panel.min.y + L.text_panel.max.y) / 2);
  return sheet.at<cv::Vec3b>(y, x);
}

bool near_colour(cv::Vec3b p, ImU32 colour, int tolerance) {
  const ImVec4 c = ImGui::ColorConvertU32ToFloat4(colour);
  const int rgb[3] = {static_cast<int>(std::lround(c.z * 255)),
                      static_cast<int>(std::lround(c.y * 255)),
                      static_cast<int>(std::lround(c.x * 255))};  // as B, G, R
  for (int i = 0; i < 3; ++i)
    if (std::abs(int{p[i]} - rgb[i]) > tolerance) return false;
  return true;
}

// Share of the rectangle's edge points (mapped from image to sheet pixels) that have a pixel of
// `colour` within 2 px.
double edge_colour_share(const cv::Mat& sheet, const SheetRect& picture, cv::Size image,
                         const cv::Rect2f& box, ImU32 colour) {
  const float sx = picture.width() / static_cast<float>(image.width);
  const float sy = picture.height() / static_cast<float>(image.height);
  const float x0 = picture.min.x + box.x * sx, x1 = picture.min.x + (box.x + box.width) * sx;
  const float y0 = picture.min.y + box.y * sy, y1 = picture.min.y + (box.y + box.height) * sy;
  auto hit = [&](float fx, float fy) {
    for (int dy = -2; dy <= 2; ++dy)
      for (int dx = -2; dx <= 2; ++dx) {
        const int x = static_cast<int>(fx) + dx, y = static_cast<int>(fy) + dy;
        if (near_colour(sheet.at<cv::Vec3b>(y, x), colour, 30)) return true;
      }
    return false;
  };
  int hits = 0, n = 0;
  // The middle of each side: the label tab covers part of the top-left corner.
  for (int i = 1; i < 20; ++i) {
    const float t = 0.2f + 0.6f * static_cast<float>(i) / 20;
    hits += hit(x0, y0 + t * (y1 - y0)) + hit(x1, y0 + t * (y1 - y0)) + hit(x0 + t * (x1 - x0), y1);
    n += 3;
  }
  return static_cast<double>(hits) / n;
}

TEST(SheetLayoutTest, PanelsSideBySideAboveTheAnnotation) {
  const SheetLayout L = sheet_layout(ImVec2(1600, 900));
  EXPECT_FLOAT_EQ(L.ego_area.width(), L.roadside_area.width());
  EXPECT_FLOAT_EQ(L.ego_area.height(), L.roadside_area.height());
  EXPECT_FLOAT_EQ(L.ego_area.min.y, L.roadside_area.min.y);
  EXPECT_LT(L.ego_area.max.x, L.roadside_area.min.x);
  EXPECT_LE(L.roadside_area.max.x, 1600);
  EXPECT_GE(L.ego_area.width(), 780);
  EXPECT_LE(L.ego_area.max.y, L.text_panel.min.y);
  EXPECT_LE(L.text_panel.max.y, L.footer.min.y);
  EXPECT_GT(L.text_panel.height(), 300);
  EXPECT_FLOAT_EQ(L.footer.max.y, 900);

  // Aspect kept, centred, whole pixels.
  const SheetRect tall = letterbox(L.ego_area, 1080, 1920);
  EXPECT_FLOAT_EQ(tall.height(), L.ego_area.height());
  EXPECT_NEAR(tall.width() / tall.height(), 1080.0 / 1920.0, 0.01);
  EXPECT_NEAR(tall.min.x - L.ego_area.min.x, L.ego_area.max.x - tall.max.x, 1.0);
  EXPECT_FLOAT_EQ(tall.min.x, std::floor(tall.min.x));
}

TEST_F(SheetRender, PanelsShowTheEgoAndRoadsidePictures) {
  const SheetData d = annotated_sheet();
  const cv::Mat sheet = renderer().render(d);
  ASSERT_EQ(sheet.type(), CV_8UC3);
  ASSERT_EQ(sheet.cols, 1600);
  ASSERT_EQ(sheet.rows, 900);
  const SheetLayout L = layout();
  const SheetRect ego = letterbox(L.ego_area, d.ego.bgr.cols, d.ego.bgr.rows);
  const SheetRect road = letterbox(L.roadside_area, d.roadside.bgr.cols, d.roadside.bgr.rows);
  EXPECT_LT(panel_difference(sheet, ego, d.ego.bgr), 3.0);
  EXPECT_LT(panel_difference(sheet, road, d.roadside.bgr), 3.0);
  // The comparison can tell the pictures apart: swapped, they are far off.
  EXPECT_GT(panel_difference(sheet, ego, d.roadside.bgr), 50.0);
  EXPECT_GT(panel_difference(sheet, road, d.ego.bgr), 50.0);
  cv::Mat upside_down;
  cv::flip(d.ego.bgr, upside_down, 0);
  EXPECT_GT(panel_difference(sheet, ego, upside_down), 20.0);
}

TEST_F(SheetRender, AnnotationPanelHasTextAndIsBlankWithout) {
  SheetData d = annotated_sheet();
  const SheetLayout L = layout();
  const cv::Mat with_text = renderer().render(d);
  const cv::Vec3b bg = background_of(with_text, L);
  EXPECT_GT(ink_pixels(with_text, L.text_panel, bg), 1000);
  EXPECT_GT(ink_pixels(with_text, L.details_panel, bg), 1000);

  d.text.clear();
  const cv::Mat no_text = renderer().render(d);
  EXPECT_EQ(ink_pixels(no_text, L.text_panel, bg), 0);
  EXPECT_GT(ink_pixels(no_text, L.details_panel, bg), 1000);

  d.fields.clear();
  d.checks.clear();
  d.objects.clear();
  const cv::Mat empty = renderer().render(d);
  EXPECT_EQ(ink_pixels(empty, L.text_panel, bg), 0);
  EXPECT_EQ(ink_pixels(empty, L.details_panel, bg), 0);
  // Only the annotation went: the pictures are still there.
  const SheetRect ego = letterbox(L.ego_area, d.ego.bgr.cols, d.ego.bgr.rows);
  EXPECT_LT(panel_difference(empty, ego, d.ego.bgr), 3.0);
}

TEST_F(SheetRender, BoxesAreDrawnInTheSourceColours) {
  SheetData d = annotated_sheet();
  const cv::Rect2f van(600, 300, 400, 300);
  const cv::Rect2f car(1200, 500, 300, 250);
  d.roadside.boxes = {{van, {}, "van a1b2c3", BoxSource::InfraOnly}};
  d.ego.boxes = {{car, {}, "car d4e5f6", BoxSource::EgoOnly}};
  const cv::Mat sheet = renderer().render(d);
  const SheetLayout L = layout();
  const SheetRect road = letterbox(L.roadside_area, 1920, 1080);
  const SheetRect ego = letterbox(L.ego_area, 1920, 1080);
  const ImU32 orange = box_source_colour(BoxSource::InfraOnly);
  const ImU32 blue = box_source_colour(BoxSource::EgoOnly);
  EXPECT_GT(edge_colour_share(sheet, road, {1920, 1080}, van, orange), 0.95);
  EXPECT_GT(edge_colour_share(sheet, ego, {1920, 1080}, car, blue), 0.95);
  // Nothing orange where no box was asked for, on either picture.
  EXPECT_LT(edge_colour_share(sheet, ego, {1920, 1080}, car, orange), 0.05);
  EXPECT_LT(edge_colour_share(sheet, road, {1920, 1080}, car, orange), 0.05);

  // A polygon outline (a projected 3D box) works as well as a rectangle.
  d.roadside.boxes = {
      {{}, {{600, 300}, {1000, 300}, {1000, 600}, {600, 600}}, "", BoxSource::Both}};
  const cv::Mat poly = renderer().render(d);
  EXPECT_GT(edge_colour_share(poly, road, {1920, 1080}, van, box_source_colour(BoxSource::Both)),
            0.95);
}

TEST_F(SheetRender, SameDataGivesIdenticalPixels) {
  const SheetData a = annotated_sheet();
  SheetData b = annotated_sheet();
  b.text[1].body = std::string(4000, 'x');  // overflows its panel: a scrollbar appears
  for (int i = 0; i < 60; ++i) b.objects.push_back(b.objects[0]);
  const cv::Mat first = renderer().render(a);
  const cv::Mat other = renderer().render(b);
  const cv::Mat again = renderer().render(a);
  // The long text and 60 more rows grow that sheet; the next is drawn as if it were the first.
  EXPECT_GT(other.rows, first.rows);
  ASSERT_EQ(again.size(), first.size());
  EXPECT_EQ(cv::norm(first, again, cv::NORM_INF), 0);
}

TEST_F(SheetRender, TwoRenderersAliveAtOnceDrawTheSame) {
  const SheetData a = annotated_sheet();
  const cv::Mat first = renderer().render(a);
  OffscreenRenderer second;  // its own EGL and ImGui contexts beside the fixture's
  const cv::Mat other = second.render(a);
  EXPECT_EQ(cv::norm(first, other, cv::NORM_INF), 0);
  EXPECT_EQ(cv::norm(first, renderer().render(a), cv::NORM_INF), 0);
}

TEST_F(SheetRender, ImagesSharedBySheetsAreUploadedOnce) {
  renderer().clear_texture_cache();
  const OffscreenStats before = renderer().stats();
  SheetData d = annotated_sheet();
  for (int i = 0; i < 16; ++i) {
    d.item_id = "val_003446/L3/q" + std::to_string(i);
    renderer().render(d);
  }
  const OffscreenStats after = renderer().stats();
  EXPECT_EQ(after.sheets - before.sheets, 16u);
  EXPECT_EQ(after.texture_uploads - before.texture_uploads, 2u);
  EXPECT_EQ(after.cache_hits - before.cache_hits, 30u);

  // Without a key an image is uploaded for every sheet.
  d.ego.key.clear();
  renderer().render(d);
  renderer().render(d);
  EXPECT_EQ(renderer().stats().texture_uploads - after.texture_uploads, 2u);
}

TEST_F(SheetRender, MissingImageDrawsAPlaceholder) {
  SheetData d = annotated_sheet();
  d.ego.bgr.release();
  d.ego.boxes = {{{10, 10, 100, 100}, {}, "ghost", BoxSource::EgoOnly}};  // nowhere to draw
  const cv::Mat sheet = renderer().render(d);
  const SheetLayout L = layout();
  const SheetRect road = letterbox(L.roadside_area, 1920, 1080);
  EXPECT_LT(panel_difference(sheet, road, d.roadside.bgr), 3.0);
  // The ego panel is the flat placeholder with its red frame and message, and no blue.
  const cv::Vec3b panel = sheet.at<cv::Vec3b>(static_cast<int>(L.ego_area.min.y) + 5,
                                              static_cast<int>(L.ego_area.min.x) + 5);
  EXPECT_GT(ink_pixels(sheet, L.ego_area, panel), 100);
  EXPECT_LT(ink_pixels(sheet, L.ego_area, panel), 12000);
  const cv::Mat area = sheet(pixels(L.ego_area));
  int blue = 0;
  for (int y = 0; y < area.rows; ++y)
    for (int x = 0; x < area.cols; ++x)
      blue += near_colour(area.at<cv::Vec3b>(y, x), box_source_colour(BoxSource::EgoOnly), 30);
  EXPECT_EQ(blue, 0);
}

TEST_F(SheetRender, PngHoldsTheRenderedSheet) {
  const SheetData d = annotated_sheet();
  const auto dir = std::filesystem::temp_directory_path() / "covlm_review_sheet_test";
  std::filesystem::create_directories(dir);
  const auto path = dir / "val_003446_L3_rel_distance_2.png";
  renderer().render_png(d, path);
  const cv::Mat png = cv::imread(path.string(), cv::IMREAD_COLOR);
  ASSERT_FALSE(png.empty());
  EXPECT_EQ(cv::norm(png, renderer().render(d), cv::NORM_INF), 0);
  std::filesystem::remove_all(dir);

  EXPECT_THROW(renderer().render_png(d, dir / "no" / "such" / "dir.png"), std::runtime_error);
}

TEST_F(SheetRender, WriterThreadsWriteEverySheet) {
  const auto dir = std::filesystem::temp_directory_path() / "covlm_review_sheet_writer_test";
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  SheetData d = annotated_sheet();
  std::vector<cv::Mat> expected;
  {
    SheetPngWriter writer(2, 2);
    for (int i = 0; i < 5; ++i) {
      d.footer = "sheet " + std::to_string(i);
      expected.push_back(renderer().render(d));
      writer.write(expected.back(), dir / ("sheet_" + std::to_string(i) + ".png"));
    }
    writer.finish();
    EXPECT_EQ(writer.written(), 5u);
  }
  // Each file holds its own sheet: the renderer never drew into a sheet still queued.
  for (int i = 0; i < 5; ++i) {
    const cv::Mat png = cv::imread((dir / ("sheet_" + std::to_string(i) + ".png")).string());
    ASSERT_FALSE(png.empty()) << i;
    EXPECT_EQ(cv::norm(png, expected[i], cv::NORM_INF), 0) << i;
  }
  EXPECT_GT(cv::norm(expected[0], expected[4], cv::NORM_INF), 0);

  SheetPngWriter failing(1, 2);
  failing.write(expected[0], dir / "missing" / "sheet.png");
  EXPECT_THROW(failing.finish(), std::runtime_error);
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace covlm::review
