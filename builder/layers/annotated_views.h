// Annotated views (rules-v2/v3 "Annotated views"): the images a model is shown in CDQA
// evaluation, and the review sheets show the reviewer. The source image is resized to the pixel
// budget and every catalog object the view sees gets its box and its label drawn in one colour:
// the neutral token (v2, `O7`) or the token and its catalog distance (v3, `O417 23.4 m`). Labels
// never overlap one another or leave the image (builder/geometry/label_placement.h).
//
// The one home of the drawing: the release writes these images, the review sheets draw the same
// ones, and both go through draw_annotated_view().
//
// Boxes, per side: the matched side label's 2d_box from that side's camera label file (the label
// with the same token, else the same track id) when it has positive area; else the side label's
// 3D box projected through that side's calibration (LiDAR -> camera, intrinsics), clipped to the
// image. An object with a corner behind the camera, or wholly outside the image, is not drawn.
#pragma once

#include <cstdint>
#include <filesystem>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "builder/layers/records.h"
#include "builder/rules.h"
#include "builder/spd/types.h"

namespace covlm::views {

// A box to draw, in source-image pixels, with its neutral token and its label's text.
struct ViewBox {
  std::string token;
  cv::Rect2d box;
  std::string text;  // what the label reads; empty: the token
};

// What a drawn label occupies, in output pixels: the release's record of each view
// (cdqa_eval/views.jsonl), which the label reader of the validity report and the tests read.
struct DrawnBox {
  std::string token;
  std::string text;    // the label's text
  cv::Rect box;        // the rectangle drawn (clipped to the image)
  cv::Rect label;      // the filled label, inside the image; empty when it found no free place
  bool leader = false; // the label sits away from the box, tied to it by a line
};

// The size an image of `source` pixels is resized to (Qwen2-VL's smart_resize): sides multiples
// of `side_multiple`, area at most the budget, the aspect ratio kept as far as the multiples allow.
// 1920 x 1080 -> 1344 x 768.
cv::Size budget_size(cv::Size source, const ViewRules& rules);

// Resizes (INTER_AREA) and draws. Boxes are scaled with the image; `drawn` (optional) gets
// what was drawn, in draw order (the input order).
cv::Mat draw_annotated_view(const cv::Mat& source, const std::vector<ViewBox>& boxes, const ViewRules& rules,
                            std::vector<DrawnBox>* drawn = nullptr);

// JPEG at the rules' quality, baseline, no optimisation pass: the same pixels give the same bytes.
std::string encode_jpeg(const cv::Mat& image, int quality);

// A black image of the given size, as JPEG.
std::string blank_jpeg(cv::Size size, int quality);

// Reads and decodes a JPEG, checking it is whole first (a truncated file decodes to a grey
// half-image without an error in libjpeg). Throws std::runtime_error naming the file.
cv::Mat decode_jpeg_file(const std::filesystem::path& file);

// One side's camera model and labels for one frame, read from the SPD tree.
struct SideFiles {
  spd::Intrinsics intrinsics;
  geom::Affine3 lidar_to_camera;  // rigid on the vehicle side, a general 3x3 on the roadside
  std::map<std::string, spd::Label> lidar_labels;  // by token (label/lidar or label/virtuallidar)
  std::vector<spd::Label> camera_labels;           // label/camera
};

// vehicle-side/{calib/camera_intrinsic, calib/lidar_to_camera, label/lidar, label/camera}/{frame}.json
// or the infrastructure side's (calib/virtuallidar_to_camera, label/virtuallidar). Throws
// std::runtime_error naming the file and field on a missing or malformed file.
SideFiles read_side_files(const std::filesystem::path& spd_root, bool vehicle_side, const std::string& frame_id);

// The box of one side label on that side's image of `image_size`, or nullopt (not drawn).
std::optional<cv::Rect2d> label_box(const SideFiles& side, const std::string& label_token, cv::Size image_size);

// An object of a frame's catalog as the views need it.
struct ViewObject {
  std::string token;  // neutral O#
  SourceView source = SourceView::Unmatched;
  std::string ego_label_token, infra_label_token;
  double distance_m = 0;  // the catalog distance, printed on v3 labels
};

// The boxes of one view: ego (sources both, ego_only) or roadside (both, infra_only), in the
// objects' order (the catalog's, nearest first: the nearest get the first pick of label places).
// Labels read the token, and with `rules.label_distance` its distance as answers print it.
std::vector<ViewBox> view_boxes(const std::vector<ViewObject>& objects, const SideFiles& side, bool ego_view,
                                cv::Size image_size, const ViewRules& rules);

// The view's record as JSON: {"size": [w, h], "labels": [{token, text, box, label, leader}]}
// (rectangles as [x, y, w, h]); a label that found no place has "label": null.
nlohmann::json drawn_json(cv::Size size, const std::vector<DrawnBox>& drawn);

}  // namespace covlm::views
