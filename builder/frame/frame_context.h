// The frame model that drafting, review and export share, loaded once from the work database:
// the frame, its L1 records under their released ids, its CDQA items and its planning target;
// and the texts the prompts, the offline drafter and the review sheets show of them.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "builder/checks/checks.h"
#include "builder/layers/annotated_views.h"
#include "builder/layers/cdqa.h"
#include "builder/layers/records.h"
#include "builder/rules.h"
#include "db/work_db.h"

namespace covlm {

struct IdentifiedObject {
  std::string id;     // released id: E# / I#
  std::string token;  // neutral catalog token: O#
  const ObjectRecord* record = nullptr;
};

struct FrameContext {
  FrameRecord frame;
  std::vector<ObjectRecord> objects;
  std::vector<IdentifiedObject> catalog;  // nearest first
  std::vector<CdqaItem> cdqa;             // template order
  std::optional<PlanningTarget> plan;
  checks::ObjectTable table;              // released id -> source and position bin

  const IdentifiedObject* by_token(const std::string& token) const;
  const IdentifiedObject* by_id(const std::string& id) const;
  bool is_cp_example() const;
};

// A CP example gets an L4 rationale: a complete horizon and a complete plan.
inline bool is_cp_example(const FrameRecord& f, const std::optional<PlanningTarget>& plan) {
  return f.complete_horizon && plan && plan->complete;
}
inline bool FrameContext::is_cp_example() const { return covlm::is_cp_example(frame, plan); }

// The objects hold pointers into `objects`: a FrameContext is not copied after loading.
std::unique_ptr<FrameContext> load_frame_context(db::WorkDb& db, const FrameRecord& frame);

// The frame's catalog as the annotated views draw it (the release and the review sheets alike).
std::vector<views::ViewObject> view_objects(const FrameContext& ctx);

// L4's critical objects (rules-v1 "L4"): non-parked within the first range or any within the
// second, ranked by distance plus a penalty when behind, at most the configured number.
std::vector<const IdentifiedObject*> critical_objects(const FrameContext& ctx, const L4Rules& rules);

// "ahead on the left", "behind", "alongside", ... for a position bin.
std::string position_phrase(const std::string& bin);
std::string source_phrase(SourceView s);  // "seen from the ego and the roadside", ...
std::string motion_phrase(MotionState m);  // "going straight", "parked", ...

// One line per object: "[E1] car, 12.3 m ahead on the left (bearing -20 deg, position [-4.2,
// 11.5]), going straight at 5.2 m/s, same direction, seen from the ego and the roadside".
std::string object_line(const IdentifiedObject& o);
std::string records_text(const std::vector<const IdentifiedObject*>& objects);
std::string records_text(const FrameContext& ctx);
// "go straight (GO_STRAIGHT); recorded path [[0.0, 4.1], ...] over 3.0 s": a reference of the
// observed behaviour for L4 prompts.
std::string recorded_behaviour_text(const PlanningTarget& plan);
std::string command_phrase(Command c);  // "continues straight", "slows down", ...

}  // namespace covlm
