// Where box labels go so that none covers another and none leaves the picture: the one home of
// the placement the review sheets and the annotated CDQA views share. Plain arithmetic on
// rectangles in any pixel unit (sheet pixels as floats, image pixels as whole numbers).
//
// Each label, in the order given (the caller puts the most important first), takes the first
// free place of: above the box's left end, above its right end, below it, inside its top; then
// the nearest free row above or below the box (tied to it by a leader line); then the free place
// nearest the box anywhere in the picture (leader line). Busy scenes stack boxes tightly, and a
// label hidden under another one names the wrong object.
#pragma once

#include <optional>
#include <vector>

namespace covlm::placement {

struct Rect {
  float x0 = 0, y0 = 0, x1 = 0, y1 = 0;  // min and max corners
  float width() const { return x1 - x0; }
  float height() const { return y1 - y0; }
  bool overlaps(const Rect& o) const { return x0 < o.x1 && o.x0 < x1 && y0 < o.y1 && o.y0 < y1; }
};

struct LabelRequest {
  Rect box;                    // what the label names
  float width = 0, height = 0; // the label's size
};

struct PlacedLabel {
  Rect label;
  bool leader = false;  // away from the box: draw a line from the label to the box's corner
};

struct PlacementOptions {
  // Steps of the last resort's search; a finer step finds a place nearer the box, slower.
  float column_step = 8;
  // Whole-number positions (image pixels): corners are floored.
  bool whole_pixels = true;
};

// One entry per request: nullopt when the label does not fit anywhere free (or is larger than
// the picture); then it is not drawn, and the caller says so.
std::vector<std::optional<PlacedLabel>> place_labels(const std::vector<LabelRequest>& requests, const Rect& picture,
                                                     const PlacementOptions& options = {});

// Pairs of labels that overlap (0 for whatever place_labels returns; for checking records).
int count_overlapping_pairs(const std::vector<Rect>& labels);

}  // namespace covlm::placement
