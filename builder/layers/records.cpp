#include "builder/layers/records.h"

#include <array>

namespace covlm {
namespace {
constexpr std::array<std::string_view, 4> kSource = {"both", "ego_only", "infra_only", "unmatched"};
constexpr std::array<std::string_view, 6> kMotion = {"parked", "stopped_at_signal", "turning",
                                                     "moving_slowly", "going_straight", "unknown"};
constexpr std::array<std::string_view, 4> kHeading = {"same direction", "opposite direction",
                                                      "crossing", "unknown"};
}  // namespace

std::string_view source_view_name(SourceView s) { return kSource[static_cast<size_t>(s)]; }

std::string_view public_visibility_source(SourceView s) {
  return s == SourceView::Unmatched ? "unknown" : source_view_name(s);
}

std::optional<SourceView> parse_source_view(std::string_view s) {
  for (size_t i = 0; i < kSource.size(); ++i)
    if (s == kSource[i]) return static_cast<SourceView>(i);
  return std::nullopt;
}

std::string_view motion_state_name(MotionState m) { return kMotion[static_cast<size_t>(m)]; }

std::optional<MotionState> parse_motion_state(std::string_view s) {
  for (size_t i = 0; i < kMotion.size(); ++i)
    if (s == kMotion[i]) return static_cast<MotionState>(i);
  return std::nullopt;
}

std::string_view motion_rule_name(MotionRule r) { return r == MotionRule::Map ? "map" : "track"; }

std::optional<MotionRule> parse_motion_rule(std::string_view s) {
  if (s == "map") return MotionRule::Map;
  if (s == "track") return MotionRule::Track;
  return std::nullopt;
}

std::string_view relative_heading_name(RelativeHeading h) { return kHeading[static_cast<size_t>(h)]; }

}  // namespace covlm
