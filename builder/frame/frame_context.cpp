#include "builder/frame/frame_context.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <memory>

namespace covlm {

const IdentifiedObject* FrameContext::by_token(const std::string& token) const {
  for (const auto& o : catalog)
    if (o.token == token) return &o;
  return nullptr;
}

const IdentifiedObject* FrameContext::by_id(const std::string& id) const {
  for (const auto& o : catalog)
    if (o.id == id) return &o;
  return nullptr;
}

std::unique_ptr<FrameContext> load_frame_context(db::WorkDb& db, const FrameRecord& frame) {
  auto ctx = std::make_unique<FrameContext>();
  ctx->frame = frame;
  ctx->objects = db.objects(frame.sample_id);
  ctx->cdqa = db.cdqa_items(frame.sample_id);
  ctx->plan = db.plan(frame.sample_id);
  for (const CatalogEntry& e : db.catalog(frame.sample_id)) {
    const ObjectRecord* rec = nullptr;
    for (const auto& o : ctx->objects)
      if (o.object_index == e.object_index) rec = &o;
    if (!rec) continue;
    ctx->catalog.push_back({e.released_id, e.token, rec});
    ctx->table[e.released_id] = {std::string(source_view_name(rec->source)), rec->position_bin};
  }
  return ctx;
}

std::vector<views::ViewObject> view_objects(const FrameContext& ctx) {
  std::vector<views::ViewObject> out;
  for (const auto& o : ctx.catalog)
    out.push_back({o.token, o.record->source, o.record->ego_label_token, o.record->infra_label_token,
                   o.record->distance_m});
  return out;
}

std::vector<const IdentifiedObject*> critical_objects(const FrameContext& ctx, const L4Rules& r) {
  std::vector<std::pair<double, const IdentifiedObject*>> ranked;
  for (const auto& o : ctx.catalog) {
    const ObjectRecord& rec = *o.record;
    const bool near = rec.distance_m <= r.critical_any_max_distance_m;
    const bool moving_near = rec.motion != MotionState::Parked && rec.distance_m <= r.critical_non_parked_max_distance_m;
    if (!near && !moving_near) continue;
    const double penalty = rec.y_forward < r.critical_behind_forward_m ? r.critical_behind_penalty_m : 0.0;
    ranked.emplace_back(rec.distance_m + penalty, &o);
  }
  // Stable on ties: the catalog is already ordered by distance.
  std::stable_sort(ranked.begin(), ranked.end(), [](const auto& a, const auto& b) { return a.first < b.first; });
  std::vector<const IdentifiedObject*> out;
  for (const auto& [score, o] : ranked)
    if (static_cast<int>(out.size()) < r.critical_max_objects) out.push_back(o);
  return out;
}

std::string position_phrase(const std::string& bin) {
  if (bin == "front") return "ahead";
  if (bin == "front_left") return "ahead on the left";
  if (bin == "front_right") return "ahead on the right";
  if (bin == "left") return "on the left";
  if (bin == "right") return "on the right";
  if (bin == "rear") return "behind";
  if (bin == "rear_left") return "behind on the left";
  if (bin == "rear_right") return "behind on the right";
  return "alongside";
}

std::string source_phrase(SourceView s) {
  switch (s) {
    case SourceView::Both: return "seen from the ego and the roadside";
    case SourceView::EgoOnly: return "seen from the ego only";
    case SourceView::InfraOnly: return "seen from the roadside only";
    case SourceView::Unmatched: break;
  }
  return "unmatched";
}

std::string motion_phrase(MotionState m) {
  std::string s(motion_state_name(m));
  std::replace(s.begin(), s.end(), '_', ' ');
  return s == "unknown" ? "motion unknown" : s;
}

namespace {
std::string fmt(const char* f, double v) {
  char b[48];
  std::snprintf(b, sizeof b, f, v);
  return b;
}
}  // namespace

std::string object_line(const IdentifiedObject& o) {
  const ObjectRecord& r = *o.record;
  std::string s = "[" + o.id + "] " + r.category + ", " + fmt("%.1f", r.distance_m) + " m " +
                  position_phrase(r.position_bin) + " (bearing " + fmt("%.0f", r.bearing_deg) + " deg, position [" +
                  fmt("%.1f", r.x_lateral) + ", " + fmt("%.1f", r.y_forward) + "]), " + motion_phrase(r.motion);
  if (r.motion != MotionState::Parked && r.motion != MotionState::Unknown)
    s += " at " + fmt("%.1f", r.smoothed_speed_mps) + " m/s";
  if (r.heading != RelativeHeading::Unknown) s += ", " + std::string(relative_heading_name(r.heading));
  return s + ", " + source_phrase(r.source);
}

std::string records_text(const std::vector<const IdentifiedObject*>& objects) {
  if (objects.empty()) return "(none)";
  std::string s;
  for (const auto* o : objects) s += object_line(*o) + "\n";
  s.pop_back();
  return s;
}

std::string records_text(const FrameContext& ctx) {
  std::vector<const IdentifiedObject*> all;
  for (const auto& o : ctx.catalog) all.push_back(&o);
  return records_text(all);
}

std::string command_phrase(Command c) {
  switch (c) {
    case Command::GoStraight: return "continues straight";
    case Command::TurnLeft: return "turns left";
    case Command::TurnRight: return "turns right";
    case Command::LateralShift: return "shifts laterally";
    case Command::Stop: return "stops";
    case Command::SlowDown: return "slows down";
    default: break;
  }
  return "moves";
}

std::string recorded_behaviour_text(const PlanningTarget& plan) {
  std::string s = "the ego " + command_phrase(plan.command) + " (" + std::string(command_name(plan.command)) +
                  "); recorded path [";
  for (size_t i = 0; i < plan.waypoints.size(); ++i)
    s += (i ? ", [" : "[") + fmt("%.1f", plan.waypoints[i].x()) + ", " + fmt("%.1f", plan.waypoints[i].y()) + "]";
  return s + "] over 3.0 s";
}

}  // namespace covlm
