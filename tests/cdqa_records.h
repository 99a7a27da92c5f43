// Hand-made records for the CDQA tests: an object at a known place, a frame, an item by id.
#pragma once

#include <cmath>
#include <optional>
#include <stdexcept>
#include <string>

#include "builder/layers/cdqa.h"

namespace covlm::testing {

// An object at (x_lat, y_fwd) in the waypoint convention; its cooperative token is `token`, or
// "coop-{index}" (the roadside slot hashes it).
inline ObjectRecord cdqa_object(int index, SourceView src, double x_lat, double y_fwd, MotionState m,
                                std::optional<double> future = std::nullopt, std::string token = "") {
  ObjectRecord o;
  o.object_index = index;
  o.coop_token = token.empty() ? "coop-" + std::to_string(index) : token;
  o.source = src;
  o.x_lateral = x_lat;
  o.y_forward = y_fwd;
  o.distance_m = std::hypot(x_lat, y_fwd);
  o.motion = m;
  o.category = "car";
  o.future_distance_m = future;
  return o;
}

inline const CdqaItem& cdqa_item(const FrameCdqa& f, const std::string& id) {
  for (const auto& i : f.items)
    if (i.template_id == id) return i;
  throw std::runtime_error("no item " + id);
}

inline FrameRecord cdqa_frame() {
  FrameRecord f;
  f.sample_id = "val_000123";
  f.ego_image = "vehicle-side/image/000123.jpg";
  f.infra_image = "infrastructure-side/image/000045.jpg";
  return f;
}

}  // namespace covlm::testing
