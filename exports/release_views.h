// The release's annotated CDQA images (rules-v2 "Annotated views", "Roadside-input conditions"):
// for every evaluation frame its ego view and its roadside view, the shuffled donors' roadside
// views annotated with the donors' own tokens, and one black image per roadside-view size.
//
// Files, under cdqa_eval/images/ in the release:
//   {sample_id}.ego.jpg        the annotated ego view
//   {sample_id}.roadside.jpg   the annotated roadside view (of an evaluation frame or a donor)
//   blank_{W}x{H}.jpg          black, the size of the roadside views it stands in for
// and, beside them, cdqa_eval/views.jsonl: per annotated image what its drawing put where
// (token, box, label rectangle, label text).
// Each source JPEG is decoded once however many prompts show it (a donor that is also evaluated
// is drawn once). Rendering runs on `threads`; the bytes do not depend on the thread count.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <map>
#include <utility>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "builder/layers/annotated_views.h"
#include "builder/rules.h"

namespace covlm::exports {

inline constexpr const char* kCdqaImagesDir = "cdqa_eval/images";

struct ViewFrame {
  std::string sample_id, vehicle_frame, infra_frame;
  std::string ego_image, infra_image;  // relative to the SPD root; infra empty without a roadside frame
  std::vector<views::ViewObject> objects;  // the frame's catalog
};

struct ViewRequest {
  const ViewFrame* frame = nullptr;
  bool ego = false, roadside = false;
};

struct RenderedViews {
  std::map<std::string, std::string> ego, roadside;  // sample id -> release-relative path
  // sample id -> the black image standing in for its roadside view (of the roadside view's size;
  // of the ego view's when the frame has no roadside image)
  std::map<std::string, std::string> blank;
  // release-relative path -> what was drawn on it (views::drawn_json, with "image", "sample_id"
  // and "view"): the rows of cdqa_eval/views.jsonl, in path order
  std::map<std::string, nlohmann::json> drawn;
  int64_t images_decoded = 0;
  int64_t files = 0;
  double seconds = 0;
};

// Draws every requested view and hands each file to `write(release_relative_path, bytes)`
// (called from one thread at a time). Throws std::runtime_error naming the file for a missing,
// truncated or undecodable source image or a bad calibration or label file.
RenderedViews render_views(const std::filesystem::path& spd_root, const std::vector<ViewRequest>& requests,
                           const ViewRules& rules, int threads,
                           const std::function<void(const std::string&, const std::string&)>& write);

// The release-relative file names.
std::string ego_view_path(const std::string& sample_id);
std::string roadside_view_path(const std::string& sample_id);
std::string blank_view_path(cv::Size size);

}  // namespace covlm::exports
