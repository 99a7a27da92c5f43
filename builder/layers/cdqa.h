// L3 CDQA instantiation (paper §3 "L2-L3", Appendix B; rules-v1 "L3 (CDQA)"): the frame's object
// catalog with camera-neutral tokens, all 16 questions, the eight rule-computed answers, the
// eligibility of each scored pair, and the seven-question evaluation bundle per condition.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "builder/layers/records.h"
#include "builder/layers/templates.h"
#include "builder/rules.h"

namespace covlm {

struct CatalogEntry {
  std::string token;        // O1, O2, ... by distance
  std::string released_id;  // E# (ego_only, both) or I# (infra_only), numbered by distance
  int object_index = 0;     // into the frame's ObjectRecords
};

// Catalog objects: both / ego_only / infra_only within the catalog range, nearest first.
std::vector<CatalogEntry> build_catalog(const std::vector<ObjectRecord>& objects, const CdqaRules& r);

struct CdqaItem {
  std::string template_id;
  std::string use;                  // scored / diagnostic / unscored
  std::string answer_source;        // rule / drafted
  std::string question_released;    // with [E#]/[I#]
  std::string question_neutral;     // with [O#]
  std::vector<std::string> slot_tokens;  // neutral tokens filling the template's slots ("" if none)
  nlohmann::json rule_answer;       // null for drafted templates
  nlohmann::json rule_fields;       // the facts the answer follows from
  bool eligible = true;             // scored and diagnostic items only; others true
  std::string exclusion_reason;     // why not eligible
};

struct FrameCdqa {
  std::vector<CatalogEntry> catalog;
  std::vector<CdqaItem> items;        // template order (16)
  std::vector<nlohmann::json> bundles;  // one per condition, in TemplateSet::conditions order
};

// `plan` is the frame's planning target (incomplete for frames without a full horizon).
FrameCdqa build_frame_cdqa(const FrameRecord& frame, const std::vector<ObjectRecord>& objects,
                           const PlanningTarget& plan, const TemplateSet& templates,
                           const Rules& rules);

// "Closer" / "Farther" / "Roughly the same" from d0 and d3 (rules-v1 margin).
std::string relative_distance_answer(double d0, double d3, const CdqaRules& r);

// "%.1f m", as catalogs and answers print distances.
std::string format_distance(double d);

}  // namespace covlm
