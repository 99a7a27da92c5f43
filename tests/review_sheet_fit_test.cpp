// Nothing on a review sheet is cut off: a 25-object catalog shows every row (the queried ones
// first, highlighted), long text grows the sheet, sizes below the readable minimum are refused;
// and a missing or truncated picture is a labelled placeholder, named on stderr, counted in the
// summary and a non-zero exit unless --allow-missing-images.
#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <memory>
#include <fstream>
#include <string>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "db/work_db.h"
#include "review/sheet/offscreen.h"
#include "review/sheet/sheet.h"
#include "review/sheet/sheet_source.h"
#include "tests/fixtures.h"

namespace covlm::review {
namespace {
namespace fs = std::filesystem;

class SheetFit : public ::testing::Test {
 protected:
  void SetUp() override {
    try {
      renderer_ = std::make_unique<OffscreenRenderer>(OffscreenOptions{1600, 900, 8, true});
    } catch (const EglUnavailable& e) {
      GTEST_SKIP() << "offscreen rendering unavailable: " << e.what();
    }
  }
  std::unique_ptr<OffscreenRenderer> renderer_;
};

bool near(cv::Vec3b p, int r, int g, int b, int tol = 3) {
  return std::abs(p[2] - r) <= tol && std::abs(p[1] - g) <= tol && std::abs(p[0] - b) <= tol;
}

SheetData catalog_sheet(int objects, const std::vector<int>& queried) {
  SheetData d;
  d.item_id = "val_000001.L3.relative_distance_1";
  d.layer = "L3, version 1";
  d.status = "pending";
  d.text = {{"Question", "Which is closer to the ego, [E1] or [E2]?"}, {"Answer", "[E2]"}};
  for (int i = 0; i < objects; ++i) {
    SheetObjectRow o;
    o.id = "E" + std::to_string(i + 1);
    o.category = i % 3 ? "traffic_cone" : "pedestrian";
    o.distance_m = 10.0 + 4.1 * i;
    o.position = "front_left";
    o.source = i % 2 ? BoxSource::InfraOnly : BoxSource::Both;
    o.motion = "stopped_at_signal";
    o.queried = std::find(queried.begin(), queried.end(), i) != queried.end();
    d.objects.push_back(o);
  }
  d.footer = "footer";
  return d;
}

// Rows of a vertical scan line at x (left of the cells' text) whose colour is the catalog's alternate band, the queried
// band; and the runs of the alternate band (one per odd row).
struct Bands {
  int grey_runs = 0, yellow_rows = 0, last_band_row = 0;
};
Bands scan_bands(const cv::Mat& sheet, int x, int from_y) {
  Bands b;
  bool in_grey = false;
  for (int y = from_y; y < sheet.rows; ++y) {
    const cv::Vec3b p = sheet.at<cv::Vec3b>(y, x);
    const bool grey = near(p, 238, 239, 241), yellow = near(p, 255, 240, 170);
    if (grey && !in_grey) ++b.grey_runs;
    in_grey = grey;
    b.yellow_rows += yellow;
    if (grey || yellow) b.last_band_row = y;
  }
  return b;
}

TEST_F(SheetFit, EveryRowOfA25ObjectCatalogIsDrawnQueriedFirst) {
  // Objects 5, 12 and 20 are the item's: drawn as rows 0-2 on the highlighted band.
  const SheetData d = catalog_sheet(25, {5, 12, 20});
  const cv::Mat sheet = renderer_->render(d);
  ASSERT_EQ(sheet.cols, 1600);
  // 25 rows and a header do not fit the page's 364 px details panel: the sheet grew.
  EXPECT_GT(sheet.rows, 900);
  const SheetLayout page = sheet_layout(ImVec2(1600, 900));
  const SheetLayout grown = sheet_layout(ImVec2(1600, static_cast<float>(sheet.rows)), 900);
  EXPECT_EQ(grown.ego_area.height(), page.ego_area.height());  // the pictures keep their size
  const Bands b = scan_bands(sheet, static_cast<int>(page.details_panel.min.x),
                             static_cast<int>(page.details_panel.min.y));
  // Rows 0-24: 0-2 queried (yellow), then the odd rows 3-23 banded grey: 11 bands.
  EXPECT_EQ(b.grey_runs, 11);
  EXPECT_GE(b.yellow_rows, 3 * 18);  // three rows of at least 16 px text + padding
  EXPECT_LE(b.yellow_rows, 3 * 24);
  // The last row ends above the footer, which is the sheet's bottom strip.
  EXPECT_LT(b.last_band_row, grown.footer.min.y);
  EXPECT_GT(b.last_band_row, 900 - 30);
}

TEST_F(SheetFit, ACatalogThatFitsKeepsThePageSize) {
  const cv::Mat sheet = renderer_->render(catalog_sheet(6, {}));
  EXPECT_EQ(sheet.rows, 900);
  const SheetLayout L = sheet_layout(ImVec2(1600, 900));
  const Bands b = scan_bands(sheet, static_cast<int>(L.details_panel.min.x), static_cast<int>(L.details_panel.min.y));
  EXPECT_EQ(b.grey_runs, 3);  // rows 1, 3, 5
  EXPECT_EQ(b.yellow_rows, 0);
}

TEST_F(SheetFit, LongTextGrowsTheSheetInsteadOfCuttingIt) {
  SheetData d = catalog_sheet(2, {});
  std::string body;
  for (int i = 0; i < 120; ++i) body += "The roadside camera sees object number " + std::to_string(i) + ". ";
  body += "LASTWORDS";
  d.text.push_back({"Reason", body});
  const cv::Mat sheet = renderer_->render(d);
  ASSERT_GT(sheet.rows, 900);
  // The grown part of the text panel holds text (ink), and the strip just above the footer is
  // where the last line ends, not beyond it.
  const SheetLayout L = sheet_layout(ImVec2(1600, static_cast<float>(sheet.rows)), 900);
  int ink = 0;
  for (int y = 900; y < static_cast<int>(L.footer.min.y); ++y)
    for (int x = static_cast<int>(L.text_panel.min.x); x < static_cast<int>(L.text_panel.max.x); ++x) {
      const cv::Vec3b p = sheet.at<cv::Vec3b>(y, x);
      ink += p[0] < 120 && p[1] < 120 && p[2] < 120;
    }
  EXPECT_GT(ink, 500);
}

TEST(SheetSize, BelowTheReadableMinimumIsRefused) {
  EXPECT_EQ(sheet_size_problem(1600, 900), "");
  EXPECT_EQ(sheet_size_problem(kMinSheetWidth, kMinSheetHeight), "");
  const std::string p = sheet_size_problem(800, 500);
  EXPECT_NE(p.find("800x500"), std::string::npos) << p;
  EXPECT_NE(p.find("1280x720"), std::string::npos) << p;
  SheetsOptions o;
  o.work_db = testing::temp_dir("sheet-size") / "none.db";
  o.out = testing::temp_dir("sheet-size") / "out";
  o.width = 800;
  o.height = 500;
  std::ofstream(o.work_db).put('x');
  EXPECT_THROW(render_review_sheets(o), std::invalid_argument);
  int rc = 0;
  const std::string out = testing::run_covlm("review sheets --work '" + o.work_db.string() + "' --out '" +
                                                 o.out.string() + "' --width 800 --height 500",
                                             &rc);
  EXPECT_EQ(rc, 2) << out;
  EXPECT_NE(out.find("too small"), std::string::npos) << out;
  EXPECT_FALSE(fs::exists(o.out / "x.png"));
}

// A copy of the generated tree with one frame's ego JPEG cut to two thirds and its roadside
// JPEG deleted.
TEST(ReviewSheetImages, TruncatedAndMissingPicturesArePlaceholdersNamedAndCounted) {
  try {
    OffscreenRenderer probe(OffscreenOptions{64, 64, 2, false});
  } catch (const EglUnavailable& e) {
    GTEST_SKIP() << "offscreen rendering unavailable: " << e.what();
  }
  const fs::path tree = testing::generated_tree("review-sheets", testing::review_tree_options()) / "V2X-Seq-SPD";
  const fs::path work = testing::drafted_work_db("review-sheets", testing::review_tree_options(), "sheet-bad-images");
  const fs::path dir = testing::temp_dir("sheet-bad-images-tree");
  const fs::path spd = dir / "V2X-Seq-SPD";
  fs::remove_all(spd);
  fs::copy(tree, spd, fs::copy_options::recursive);
  FrameRecord frame;
  {
    db::WorkDb w(work);
    for (const auto& f : w.frames())
      if (f.roadside_present && fs::exists(spd / f.ego_image) && fs::exists(spd / f.infra_image)) {
        frame = f;
        break;
      }
  }
  ASSERT_FALSE(frame.sample_id.empty());
  const fs::path ego = spd / frame.ego_image, road = spd / frame.infra_image;
  {
    std::ifstream in(ego, std::ios::binary);
    std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    in.close();
    std::ofstream(ego, std::ios::binary | std::ios::trunc).write(bytes.data(), static_cast<std::streamsize>(bytes.size() * 2 / 3));
  }
  fs::remove(road);
  const fs::path out = dir / "sheets";
  const std::string args = "review sheets --work '" + work.string() + "' --spd '" + spd.string() + "' --out '" +
                           out.string() + "' --sample " + frame.sample_id + " --layer L4";
  int rc = 0;
  const std::string log = testing::run_covlm(args, &rc);
  EXPECT_EQ(rc, 6) << log;
  EXPECT_NE(log.find("unreadable: " + ego.string() + " (truncated JPEG"), std::string::npos) << log;
  EXPECT_NE(log.find("missing: " + road.string()), std::string::npos) << log;
  EXPECT_NE(log.find("0 images decoded, 2 missing or unreadable"), std::string::npos) << log;
  EXPECT_EQ(testing::run_covlm(args + " --allow-missing-images", &rc).find("2 missing or unreadable") != std::string::npos, true);
  EXPECT_EQ(rc, 0);

  const cv::Mat sheet = cv::imread((out / (frame.sample_id + ".L4.png")).string());
  ASSERT_FALSE(sheet.empty());
  const SheetLayout L = sheet_layout(ImVec2(1600, static_cast<float>(sheet.rows)), 900);
  for (const SheetRect& r : {L.ego_area, L.roadside_area}) {
    // A red frame around a flat panel, and red title text in its middle: not a grey picture.
    EXPECT_TRUE(near(sheet.at<cv::Vec3b>(static_cast<int>(r.min.y) + 1, static_cast<int>(r.min.x + r.width() / 2)), 192, 0, 0, 40));
    int red = 0;
    for (int y = static_cast<int>(r.min.y) + 10; y < static_cast<int>(r.max.y) - 10; ++y)
      for (int x = static_cast<int>(r.min.x) + 10; x < static_cast<int>(r.max.x) - 10; ++x) {
        const cv::Vec3b p = sheet.at<cv::Vec3b>(y, x);
        red += p[2] > 150 && p[1] < 90 && p[0] < 90;
      }
    EXPECT_GT(red, 100);
  }
}

}  // namespace
}  // namespace covlm::review
