// A model's answer to a drafting request, parsed against its layer's schema and held to the
// records by the five checks (and, for the eight rule-computed L3 templates, by the
// recomputed answer). The result is the annotation as stored, with every check's outcome.
#pragma once

#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "builder/frame/frame_context.h"
#include "builder/drafts/prompts.h"
#include "builder/layers/templates.h"
#include "builder/rules.h"
#include "db/drafts_db.h"

namespace covlm::drafts {

// The sixth check, L3 rule-computed templates only: the drafted answer and reason agree with
// the recomputed answer.
inline constexpr const char* kRuleAnswerCheck = "rule_answer";

struct Evaluation {
  nlohmann::json annotation;             // the stored record (null when the answer did not parse)
  std::vector<db::CheckRecord> checks;   // in table order; only the checks that could run
  std::vector<std::string> failures;     // "check: message", for the retry prompt and the review
  bool passed() const { return failures.empty(); }
};

// `content` is the model's text (choices[0].message.content). For L3, `item` and `tpl` are the
// CDQA item and its template.
Evaluation evaluate_l2(const std::string& content, const FrameContext& ctx, const PromptSet& p, const Rules& rules);
Evaluation evaluate_l3(const std::string& content, const FrameContext& ctx, const CdqaItem& item,
                       const CdqaTemplate& tpl, const PromptSet& p, const Rules& rules);
Evaluation evaluate_l4(const std::string& content, const FrameContext& ctx, const PromptSet& p, const Rules& rules);

// Re-runs the checks on a stored annotation (the `checks` stage; a reviewer's correction).
Evaluation recheck(const std::string& layer, const nlohmann::json& annotation, const FrameContext& ctx,
                   const CdqaItem* item, const CdqaTemplate* tpl, const PromptSet& p, const Rules& rules);

// Whether a drafted answer says the same as the recomputed one ("B", "Farther", "[I1], [I3]",
// "7.3 m"): the comparison a fair reader would make.
bool answer_agrees(const CdqaTemplate& tpl, const std::string& drafted, const std::string& recomputed);

// The L4 text with its three headed parts, as the release's l4_cot and the checks see it.
std::string l4_text(const nlohmann::json& l4, const Rules& rules);

}  // namespace covlm::drafts
