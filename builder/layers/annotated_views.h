// Annotated views (rules-v2 "Annotated views"): the images a model is shown in CDQA evaluation,
// and the review sheets show the reviewer. The source image is resized to the pixel budget and
// every catalog object the view sees gets its box and its neutral token drawn in one colour.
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

#include <opencv2/core.hpp>

#include "builder/layers/records.h"
#include "builder/rules.h"
#include "builder/spd/types.h"

namespace covlm::views {

// A box to draw, in source-image pixels, with its neutral token.
struct ViewBox {
  std::string token;
  cv::Rect2d box;
};

// What a drawn label occupies, in output pixels (for tests and for the sheets' hit areas).
struct DrawnBox {
  std::string token;
  cv::Rect box;    // the rectangle drawn (clipped to the image)
  cv::Rect label;  // the filled token label, inside the image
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
};

// The boxes of one view: ego (sources both, ego_only) or roadside (both, infra_only).
std::vector<ViewBox> view_boxes(const std::vector<ViewObject>& objects, const SideFiles& side, bool ego_view,
                                cv::Size image_size);

}  // namespace covlm::views
