// A model's answer to a drafting request, parsed against its layer's schema and held to the
// records by the five checks (and, for the eight rule-computed L3 templates, by the
// recomputed answer). The result is the annotation as stored, with every check's outcome.
#pragma once

#include <optional>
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
// the recomputed answer. Every check and its order: builder/drafts/check_table.h.
inline constexpr const char* kRuleAnswerCheck = "rule_answer";

// A field's text; "" when it is missing or not a string. Every reader of a stored answer goes
// through here (or checks the type first): a model's number or list where a string belongs is
// a check failure, never an exception.
std::string text_of(const nlohmann::json& j, const std::string& key);
// Lower-case letters and digits, every other run of characters one space ("B. Farther!" ->
// "b farther"): how answers are compared.
std::string lower_alnum(const std::string& s);
// "N/A", "none", "" and the like.
bool is_na(const std::string& s);
// The option an answer names, by letter ("B", "b)") or by text, case and punctuation ignored.
std::optional<size_t> option_index(const std::vector<std::string>& options, const std::string& answer);

struct Evaluation {
  nlohmann::json annotation;             // the stored record (null when the answer did not parse)
  std::vector<db::CheckRecord> checks;   // in table order; only the checks that could run
  std::vector<std::string> failures;     // "check: message", for the retry prompt and the review
  bool passed() const { return failures.empty(); }
};

// `content` is the model's text (choices[0].message.content). For L3, `item` and `tpl` are the
// CDQA item and its template.
Evaluation evaluate_l2(const std::string& content, const FrameContext& ctx, const PromptSet& p, const Rules& rules);
// `templates` (the catalog) lets answer_form check unsafe_maneuvers against the maneuver options.
Evaluation evaluate_l3(const std::string& content, const FrameContext& ctx, const CdqaItem& item,
                       const CdqaTemplate& tpl, const PromptSet& p, const Rules& rules,
                       const TemplateSet* templates = nullptr);
Evaluation evaluate_l4(const std::string& content, const FrameContext& ctx, const PromptSet& p, const Rules& rules);

// An answer cut off at max_tokens (finish_reason "length", not complete JSON): a schema failure
// that says so. Stored as {"unparsed_content", "finish_reason": "length", "max_tokens"}, which
// recheck judges the same way.
Evaluation cut_off(int max_tokens);

// Re-runs the checks on a stored annotation (the `checks` stage; a reviewer's correction).
// Never throws on what the annotation holds: wrong types, hand edits and unparsed answers are
// failed checks.
Evaluation recheck(const std::string& layer, const nlohmann::json& annotation, const FrameContext& ctx,
                   const CdqaItem* item, const CdqaTemplate* tpl, const PromptSet& p, const Rules& rules,
                   const TemplateSet* templates = nullptr);

// Whether a drafted answer says the same as the recomputed one ("B", "Farther", "[I1], [I3]",
// "7.3 m"): the comparison a fair reader would make.
bool answer_agrees(const CdqaTemplate& tpl, const std::string& drafted, const std::string& recomputed);

// The L4 text with its three headed parts, as the release's l4_cot and the checks see it.
std::string l4_text(const nlohmann::json& l4, const Rules& rules);

}  // namespace covlm::drafts
