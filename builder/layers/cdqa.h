// L3 CDQA instantiation (paper §3 "L2-L3", Appendix B; rules-v1 "L3 (CDQA)" with the slots,
// fallbacks, null answers and evidence tier of rules-v2): the frame's object catalog with
// camera-neutral tokens, every template's question, the rule-computed answers (one function per
// template in one table), the eligibility of each scored pair, and the evaluation bundle per
// condition.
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
  std::string token;        // O1, O2, ... by distance (v1/v2); O100-O999 by hash (v3)
  std::string released_id;  // E# (ego_only, both) or I# (infra_only), numbered by distance
  int object_index = 0;     // into the frame's ObjectRecords
};

// Catalog-eligible objects: both / ego_only / infra_only within the catalog range, nearest
// first, with their tokens by the rules' scheme. Under rules-v3 the prompt lists only the
// ego-grounded ones, but every eligible object has its token (the roadside view draws it).
// Throws std::runtime_error naming the frame when v3's token space (900) is too small.
std::vector<CatalogEntry> build_catalog(const std::string& sample_id, const std::vector<ObjectRecord>& objects,
                                        const CdqaRules& r);

// rules-v3 "Neutral tokens": in order of SHA-256("{sample_id}:{coop token}") (first 8 bytes,
// big-endian) each object takes O(100 + h mod 900), or the next free number, wrapping 999 -> 100.
inline constexpr size_t kTokenSpace = 900;
void assign_hash_tokens(const std::string& sample_id, const std::vector<ObjectRecord>& objects,
                        std::vector<CatalogEntry>& catalog);

// A bundle's `catalog_scope` under rules-v3: the catalog lists only ego-grounded objects, and an
// empty one reads kEmptyEgoSideCatalog.
inline constexpr const char* kEgoSideCatalog = "ego_grounded";
inline constexpr const char* kEmptyEgoSideCatalog = "(no ego-side object in this frame)";

struct CdqaItem {
  std::string template_id;
  std::string use;                  // scored / diagnostic / unscored
  std::string answer_source;        // rule / drafted
  std::string question_released;    // with [E#]/[I#]
  std::string question_neutral;     // with [O#]
  std::vector<std::string> slot_tokens;  // neutral tokens filling the template's slots ("" if none)
  nlohmann::json rule_answer;       // null for drafted templates, and (rules-v2) for a rule answer
                                    // that cannot be computed: such an item is never drafted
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

// Whether the rule-answer table has a function for this template (load_templates() requires one
// for every rule-computed template).
bool has_rule_answer(std::string_view template_id);

// A rule-computed item whose answer does not exist (rules-v2 "Answers that do not exist"): it is
// released with a null answer, `draft_status: not_drafted`, and is neither drafted nor reviewed.
inline bool is_not_drafted(const CdqaItem& item) {
  return item.answer_source == "rule" && item.rule_answer.is_null();
}

// "Closer" / "Farther" / "Roughly the same" from d0 and d3 (rules-v1 margin).
std::string relative_distance_answer(double d0, double d3, const CdqaRules& r);

// "%.1f m", as catalogs and answers print distances.
std::string format_distance(double d);

}  // namespace covlm
