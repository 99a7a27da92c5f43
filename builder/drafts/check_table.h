// The check table: every check a draft is held to, with the function that runs it, in the order
// of checks::kAllChecks. Drafting (and its re-asks), the checks stage and the review window all
// judge a draft through this one table; `covlm stats` reports the checks in the same order.
// Adding a check: a Check value and name (builder/checks/checks.h) and a row here.
#pragma once

#include <span>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "builder/checks/checks.h"
#include "builder/frame/frame_context.h"
#include "builder/layers/templates.h"
#include "builder/rules.h"

namespace covlm::drafts {

// What one check sees of a draft. For L3, item and tpl are the CDQA item and its template
// (null when unknown: the L3 checks then do not apply); templates gives the catalog (the
// maneuver options of unsafe_maneuvers).
struct CheckInput {
  std::string layer;                   // L2, L3, L4
  const nlohmann::json& annotation;    // the record as stored
  const checks::DraftText& text;       // its free-text fields
  const FrameContext& ctx;
  const Rules& rules;
  const CdqaItem* item = nullptr;
  const CdqaTemplate* tpl = nullptr;
  const TemplateSet* templates = nullptr;
  std::vector<std::string> schema_problems;  // found while parsing (types, enums, unknown fields)
};

struct CheckOutcome {
  bool applies = true;                 // false: not run for this draft, and not recorded
  std::vector<std::string> failures;   // empty: passed
};

struct CheckRow {
  checks::Check check;
  CheckOutcome (*run)(const CheckInput&);
};

std::span<const CheckRow> check_table();

}  // namespace covlm::drafts
