#include "builder/geometry/label_placement.h"

#include <algorithm>
#include <cmath>

namespace covlm::placement {

std::vector<std::optional<PlacedLabel>> place_labels(const std::vector<LabelRequest>& requests, const Rect& picture,
                                                     const PlacementOptions& options) {
  std::vector<std::optional<PlacedLabel>> out;
  out.reserve(requests.size());
  std::vector<Rect> placed;
  for (const LabelRequest& q : requests) {
    const float w = q.width, h = q.height;
    if (w > picture.width() || h > picture.height() || w <= 0 || h <= 0) {
      out.emplace_back();
      continue;
    }
    // The label with its top-left corner at (x, y), moved just enough to stay in the picture.
    auto at = [&](float x, float y) {
      x = std::clamp(x, picture.x0, picture.x1 - w);
      y = std::clamp(y, picture.y0, picture.y1 - h);
      if (options.whole_pixels) x = std::floor(x), y = std::floor(y);
      return Rect{x, y, x + w, y + h};
    };
    auto is_free = [&](const Rect& r) {
      return std::none_of(placed.begin(), placed.end(), [&](const Rect& p) { return p.overlaps(r); });
    };
    const Rect& b = q.box;
    std::optional<PlacedLabel> chosen;
    for (const Rect& c : {at(b.x0, b.y0 - h), at(b.x1 - w, b.y0 - h), at(b.x0, b.y1), at(b.x0, b.y0)})
      if (is_free(c)) {
        chosen = PlacedLabel{c, false};
        break;
      }
    // The nearest free row above or below, at the box's left end.
    for (int step = 1; !chosen && step < 40; ++step) {
      const float dy = h * static_cast<float>((step + 1) / 2) * (step % 2 ? -1.0f : 1.0f);
      const Rect c = at(b.x0, b.y0 - h + dy);
      if (is_free(c)) chosen = PlacedLabel{c, true};
    }
    // Anywhere in the picture, nearest the box's top-left corner first.
    if (!chosen) {
      const float step = std::max(1.0f, options.column_step);
      float best = 0;
      for (float y = picture.y0; y + h <= picture.y1 + 1e-3f; y += std::max(1.0f, h / 2)) {
        for (float x = picture.x0; x + w <= picture.x1 + 1e-3f; x += step) {
          const Rect c = at(x, y);
          const float dx = c.x0 - b.x0, dyy = c.y1 - b.y0;
          const float d = dx * dx + dyy * dyy;
          if ((!chosen || d < best) && is_free(c)) chosen = PlacedLabel{c, true}, best = d;
        }
      }
    }
    if (chosen) placed.push_back(chosen->label);
    out.push_back(chosen);
  }
  return out;
}

int count_overlapping_pairs(const std::vector<Rect>& labels) {
  int n = 0;
  for (size_t i = 0; i < labels.size(); ++i)
    for (size_t k = i + 1; k < labels.size(); ++k) n += labels[i].overlaps(labels[k]) ? 1 : 0;
  return n;
}

}  // namespace covlm::placement
