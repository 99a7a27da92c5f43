// Review sheets from a built work database (review/sheet/sheet_source.h): the sheet of an item
// shows that frame's source pictures in its panels, the referenced objects' boxes from the
// matched labels in their source colours, and text in the annotation panel; `review sheets`
// writes one PNG per item (or per frame) named by id, decoding each frame's images once.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <map>
#include <set>
#include <string>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "builder/build.h"
#include "builder/frame/frame_context.h"
#include "builder/layers/annotated_views.h"
#include "builder/paths.h"
#include "builder/rules.h"
#include "db/drafts_db.h"
#include "db/review_db.h"
#include "db/work_db.h"
#include "review/sheet/offscreen.h"
#include "review/sheet/sheet.h"
#include "review/sheet/sheet_source.h"
#include "tests/fixtures.h"

namespace covlm::review {
namespace {
namespace fs = std::filesystem;

fs::path spd_root() { return testing::generated_tree("review-sheets", testing::review_tree_options()) / "V2X-Seq-SPD"; }

fs::path fresh_db(const std::string& name) {
  return testing::drafted_work_db("review-sheets", testing::review_tree_options(), "review-sheets-" + name);
}

// A key frame with both pictures on disk, for the pixel checks.
FrameRecord paired_frame(db::WorkDb& w) {
  for (const auto& f : w.frames())
    if (f.roadside_present && fs::exists(spd_root() / f.ego_image) && fs::exists(spd_root() / f.infra_image))
      return f;
  ADD_FAILURE() << "no key frame with both images";
  return {};
}

cv::Rect pixels(const SheetRect& r) {
  return cv::Rect(static_cast<int>(r.min.x), static_cast<int>(r.min.y), static_cast<int>(r.width()),
                  static_cast<int>(r.height()));
}

// Share of a grid of points inside `picture` where the sheet matches `source` scaled to the
// picture within a few levels. A share, not a mean: the item's boxes and labels cover a few
// points by design.
double matching_share(const cv::Mat& sheet, const SheetRect& picture, const cv::Mat& source) {
  const cv::Rect r = pixels(picture);
  cv::Mat expected;
  cv::resize(source, expected, r.size(), 0, 0,
             source.cols > r.width ? cv::INTER_AREA : cv::INTER_LINEAR);
  const cv::Mat shown = sheet(r);
  int match = 0, n = 0;
  for (int gy = 0; gy < 20; ++gy)
    for (int gx = 0; gx < 30; ++gx) {
      const int x = 3 + gx * (r.width - 6) / 29, y = 3 + gy * (r.height - 6) / 19;
      const cv::Vec3b a = shown.at<cv::Vec3b>(y, x), b = expected.at<cv::Vec3b>(y, x);
      int worst = 0;
      for (int c = 0; c < 3; ++c) worst = std::max(worst, std::abs(int{a[c]} - int{b[c]}));
      match += worst <= 12;
      ++n;
    }
  return static_cast<double>(match) / n;
}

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

std::vector<std::string> png_names(const fs::path& dir) {
  std::vector<std::string> names;
  for (const auto& e : fs::directory_iterator(dir)) names.push_back(e.path().filename().string());
  std::sort(names.begin(), names.end());
  return names;
}

// Skipped with the reason when this machine has no EGL at all; any other failure fails.
class ReviewSheets : public ::testing::Test {
 protected:
  void SetUp() override {
    static std::string unavailable;
    static bool probed = false;
    if (!probed) {
      probed = true;
      try {
        OffscreenRenderer probe(OffscreenOptions{64, 64, 2, false});
      } catch (const EglUnavailable& e) {
        unavailable = e.what();
      }
    }
    if (!unavailable.empty()) GTEST_SKIP() << "offscreen rendering unavailable: " << unavailable;
  }
};

TEST(ReviewSheetSource, BoxesComeFromTheMatchedLabelsOnTheirSides) {
  const fs::path path = fresh_db("boxes");
  db::WorkDb w(path);
  const FrameRecord f = paired_frame(w);
  FrameSheetCache cache;
  cache.show_raw_images(true);  // the camera images with the reviewer's boxes, not the model's views
  const SheetData l2 = sheet_for_item(cache, w, spd_root(), db::item_id_for(f.sample_id, "L2"), "footer text");
  EXPECT_EQ(l2.item_id, f.sample_id + ".L2");
  EXPECT_EQ(l2.layer.rfind("L2, version 1", 0), 0u) << l2.layer;
  EXPECT_EQ(l2.status, "pending");
  EXPECT_EQ(l2.footer, "footer text");
  ASSERT_EQ(l2.text.size(), 3u);
  for (const auto& b : l2.text) EXPECT_FALSE(b.body.empty()) << b.heading;
  EXPECT_FALSE(l2.checks.empty());
  EXPECT_EQ(l2.ego.bgr.cols, 640);
  EXPECT_EQ(l2.roadside.bgr.rows, 384);

  // Every box is a catalog object on a side that sees it, in its source's colour.
  const auto ctx = load_frame_context(w, f);
  ASSERT_EQ(l2.objects.size(), ctx->catalog.size());
  // Each row names its token in the annotated views, so the reviewer can find it there.
  for (size_t i = 0; i < ctx->catalog.size(); ++i) {
    EXPECT_EQ(l2.objects[i].id, ctx->catalog[i].id);
    EXPECT_EQ(l2.objects[i].view_token, ctx->catalog[i].token);
    EXPECT_FALSE(l2.objects[i].view_token.empty());
  }
  std::map<std::string, SourceView> source;
  for (const auto& o : ctx->catalog) source[o.id] = o.record->source;
  auto expected_box_source = [](SourceView s) {
    return s == SourceView::Both ? BoxSource::Both : s == SourceView::EgoOnly ? BoxSource::EgoOnly : BoxSource::InfraOnly;
  };
  for (const auto& b : l2.ego.boxes) {
    ASSERT_TRUE(source.count(b.label)) << b.label;
    EXPECT_NE(source[b.label], SourceView::InfraOnly) << b.label << " is roadside-only but boxed on the ego image";
    EXPECT_EQ(b.source, expected_box_source(source[b.label]));
    EXPECT_GT(b.rect.width, 0);
  }
  for (const auto& b : l2.roadside.boxes) {
    ASSERT_TRUE(source.count(b.label)) << b.label;
    EXPECT_NE(source[b.label], SourceView::EgoOnly) << b.label << " is ego-only but boxed on the roadside image";
    EXPECT_EQ(b.source, expected_box_source(source[b.label]));
  }
  EXPECT_GT(l2.ego.boxes.size() + l2.roadside.boxes.size(), 0u);

  // An L3 record boxes only its own objects and shows its rule-computed fields.
  bool saw_rule = false;
  for (const auto& item : ctx->cdqa) {
    const SheetData l3 = sheet_for_item(cache, w, spd_root(), db::item_id_for(f.sample_id, "L3", item.template_id));
    ASSERT_GE(l3.text.size(), 3u);
    EXPECT_EQ(l3.text[0].heading, "Question");
    std::set<std::string> keys;
    for (const auto& fl : l3.fields) keys.insert(fl.key);
    EXPECT_TRUE(keys.count("answer_source"));
    EXPECT_TRUE(keys.count("eligibility"));
    if (item.answer_source == "rule") {
      saw_rule = true;
      EXPECT_TRUE(keys.count("rule_answer")) << item.template_id;
    }
    std::set<std::string> slot_ids;
    for (const auto& t : item.slot_tokens)
      if (const auto* o = t.empty() ? nullptr : ctx->by_token(t)) slot_ids.insert(o->id);
    std::set<std::string> boxed;
    for (const auto& b : l3.ego.boxes) boxed.insert(b.label);
    for (const auto& b : l3.roadside.boxes) boxed.insert(b.label);
    EXPECT_LE(boxed.size(), l2.objects.size());
    for (const auto& id : slot_ids) {
      const bool has_box_somewhere = std::any_of(l2.ego.boxes.begin(), l2.ego.boxes.end(),
                                                 [&](const SheetBox& b) { return b.label == id; }) ||
                                     std::any_of(l2.roadside.boxes.begin(), l2.roadside.boxes.end(),
                                                 [&](const SheetBox& b) { return b.label == id; });
      if (has_box_somewhere) {
        EXPECT_TRUE(boxed.count(id)) << item.template_id << " slot " << id;
      }
    }
  }
  EXPECT_TRUE(saw_rule);
  // 17 sheets of one frame, one decode per side.
  EXPECT_EQ(cache.images_decoded(), 2u);
  EXPECT_EQ(cache.frames_loaded(), 1u);

  EXPECT_THROW(sheet_for_item(cache, w, spd_root(), "val_999999.L2"), db::ReviewError);
}

TEST_F(ReviewSheets, ItemSheetsShowTheSourcePicturesAndText) {
  const fs::path path = fresh_db("items");
  FrameRecord f;
  size_t drafted = 0;
  {
    db::WorkDb w(path);
    f = paired_frame(w);
    db::StatusFilter filter;
    filter.sample_id = f.sample_id;
    for (const auto& st : db::item_statuses(w.conn(), filter)) drafted += st.version_no > 0;
  }
  ASSERT_GE(drafted, 17u);
  SheetsOptions o;
  o.work_db = path;
  o.out = testing::temp_dir("review-sheets-items-out") / "sheets";  // created by the run
  o.filter.sample_id = f.sample_id;
  const SheetsReport rep = render_review_sheets(o);  // spd_root from the database's meta
  EXPECT_EQ(rep.sheets, static_cast<int64_t>(drafted));
  EXPECT_EQ(rep.frames, 1);
  EXPECT_EQ(rep.images_decoded, 2);
  EXPECT_GT(rep.seconds, 0);

  // Named by item id, nothing left under a temporary name.
  std::vector<std::string> expected;
  {
    db::WorkDb w(path);
    db::StatusFilter filter;
    filter.sample_id = f.sample_id;
    for (const auto& st : db::item_statuses(w.conn(), filter))
      if (st.version_no > 0) expected.push_back(st.item_id + ".png");
  }
  std::sort(expected.begin(), expected.end());
  EXPECT_EQ(png_names(o.out), expected);

  const cv::Mat ego_raw = cv::imread((spd_root() / f.ego_image).string(), cv::IMREAD_COLOR);
  const cv::Mat road = cv::imread((spd_root() / f.infra_image).string(), cv::IMREAD_COLOR);
  ASSERT_FALSE(ego_raw.empty());
  ASSERT_FALSE(road.empty());
  // The sheets show the annotated views the model saw; rules-v3's labels ("O417 23.4 m") cover
  // much of a small picture, so the expectation is the toolkit's own drawing of them.
  const Rules rules = load_rules(default_rules_path());
  cv::Mat ego, road_view;
  {
    db::WorkDb w(path);
    const auto ctx = load_frame_context(w, f);
    const auto objects = view_objects(*ctx);
    ego = views::draw_annotated_view(
        ego_raw, views::view_boxes(objects, views::read_side_files(spd_root(), true, f.vehicle_frame), true, ego_raw.size(), rules.views),
        rules.views);
    road_view = views::draw_annotated_view(
        road, views::view_boxes(objects, views::read_side_files(spd_root(), false, f.infra_frame), false, road.size(), rules.views),
        rules.views);
  }
  const SheetLayout L = sheet_layout(ImVec2(1600, 900));
  const SheetRect ego_pic = letterbox(L.ego_area, ego.cols, ego.rows);
  const SheetRect road_pic = letterbox(L.roadside_area, road.cols, road.rows);
  for (const std::string& name : {f.sample_id + ".L2.png", f.sample_id + ".L3." + std::string("maneuver_choice") + ".png"}) {
    const fs::path file = o.out / name;
    if (!fs::exists(file)) continue;  // a template id this catalog does not have
    const cv::Mat sheet = cv::imread(file.string(), cv::IMREAD_COLOR);
    ASSERT_EQ(sheet.cols, 1600) << name;
    ASSERT_GE(sheet.rows, 900) << name;  // taller when the catalog needs it
    EXPECT_GT(matching_share(sheet, ego_pic, ego), 0.85) << name;
    EXPECT_GT(matching_share(sheet, road_pic, road_view), 0.85) << name;
    // The comparison tells the two pictures apart.
    EXPECT_LT(matching_share(sheet, ego_pic, road), 0.5) << name;
    const int x = static_cast<int>((L.text_panel.max.x + L.details_panel.min.x) / 2);
    const int y = static_cast<int>((L.text_panel.min.y + L.text_panel.max.y) / 2);
    const cv::Vec3b bg = sheet.at<cv::Vec3b>(y, x);
    EXPECT_GT(ink_pixels(sheet, L.text_panel, bg), 1500) << name;
    EXPECT_GT(ink_pixels(sheet, L.details_panel, bg), 1500) << name;
  }
}

TEST_F(ReviewSheets, PerFrameSheetHoldsTheFramesQaRecords) {
  const fs::path path = fresh_db("per-frame");
  FrameRecord f;
  {
    db::WorkDb w(path);
    f = paired_frame(w);
  }
  SheetsOptions o;
  o.work_db = path;
  o.spd_root = spd_root();
  o.out = testing::temp_dir("review-sheets-frame-out");
  o.filter.sample_id = f.sample_id;
  o.per_frame = true;
  const SheetsReport rep = render_review_sheets(o);
  EXPECT_EQ(rep.sheets, 1);
  EXPECT_EQ(rep.frames, 1);
  EXPECT_EQ(rep.images_decoded, 2);
  EXPECT_EQ(png_names(o.out), std::vector<std::string>{f.sample_id + ".png"});
  const cv::Mat sheet = cv::imread((o.out / (f.sample_id + ".png")).string(), cv::IMREAD_COLOR);
  ASSERT_EQ(sheet.cols, 1600);
  ASSERT_EQ(sheet.rows, o.frame_sheet_height);

  db::WorkDb w(path);
  FrameSheetCache cache;
  const SheetData d = sheet_for_frame(cache, w, spd_root(), f.sample_id);
  EXPECT_EQ(d.text.size(), 16u);  // every QA record of the frame
  EXPECT_EQ(d.item_id, f.sample_id);
  const SheetLayout L = sheet_layout(ImVec2(1600, static_cast<float>(o.frame_sheet_height)));
  const SheetRect ego_pic = letterbox(L.ego_area, d.ego.bgr.cols, d.ego.bgr.rows);
  EXPECT_GT(matching_share(sheet, ego_pic, d.ego.bgr), 0.85);
  // Records fill the tall text panel well below where a 900-pixel sheet would end.
  SheetRect lower = L.text_panel;
  lower.min.y = 900;
  lower.max.y = std::min(lower.max.y, 1300.0f);
  const int x = static_cast<int>((L.text_panel.max.x + L.details_panel.min.x) / 2);
  const cv::Vec3b bg = sheet.at<cv::Vec3b>(static_cast<int>(L.text_panel.min.y) + 5, x);
  EXPECT_GT(ink_pixels(sheet, lower, bg), 1000);
}

TEST_F(ReviewSheets, EachFramesImagesAreDecodedOnceAcrossFrames) {
  const fs::path path = fresh_db("across");
  SheetsOptions o;
  o.work_db = path;
  o.out = testing::temp_dir("review-sheets-across-out");
  o.filter.template_id = "nearest_roadside_distance";  // one L3 item per frame keeps the run short ...
  o.width = kMinSheetWidth;
  o.height = kMinSheetHeight;
  SheetsReport one = render_review_sheets(o);
  EXPECT_GE(one.frames, 2);
  EXPECT_EQ(one.sheets, one.frames);
  EXPECT_LE(one.images_decoded, 2 * one.frames);
  EXPECT_GE(one.images_decoded, one.frames);

  // ... and two layers of the same frames, interleaved by frame as item_statuses orders them,
  // still decode each frame once.
  SheetsOptions all = o;
  all.out = testing::temp_dir("review-sheets-across-all");
  all.filter = {};
  all.filter.layer = "L3";
  const SheetsReport many = render_review_sheets(all);
  EXPECT_EQ(many.frames, one.frames);
  // rules-v2: a rule answer that does not exist is not an item, so not every frame has 16.
  db::WorkDb w(path);
  db::Statement l3(w.conn(), "SELECT COUNT(*) FROM items WHERE layer = 'L3'");
  ASSERT_TRUE(l3.step());
  EXPECT_EQ(many.sheets, l3.int64(0));
  EXPECT_EQ(many.images_decoded, one.images_decoded);
}

TEST_F(ReviewSheets, StatusFilterSelectsRejectedItems) {
  const fs::path path = fresh_db("filter");
  std::string rejected;
  {
    db::WorkDb w(path);
    const FrameRecord f = paired_frame(w);
    rejected = db::item_id_for(f.sample_id, "L2");
    db::DecisionInput d;
    d.item_id = rejected;
    d.reviewer = "ana";
    d.new_reviewer = true;
    d.verdict = db::Verdict::Reject;
    d.categories = {"5"};
    db::record_decision(w.conn(), d);
  }
  SheetsOptions o;
  o.work_db = path;
  o.out = testing::temp_dir("review-sheets-filter-out");
  o.filter.status = "reject";
  const SheetsReport rep = render_review_sheets(o);
  EXPECT_EQ(rep.sheets, 1);
  EXPECT_EQ(png_names(o.out), std::vector<std::string>{rejected + ".png"});

  SheetsOptions bad = o;
  bad.work_db = o.out / "missing.db";
  EXPECT_THROW(render_review_sheets(bad), std::runtime_error);
}

}  // namespace
}  // namespace covlm::review
