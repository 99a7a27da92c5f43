#include "builder/drafts/check_table.h"

#include "builder/drafts/answer_checks.h"
#include "builder/drafts/evaluate.h"

namespace covlm::drafts {
namespace {

using json = nlohmann::json;

std::vector<std::string> messages(const std::vector<checks::Failure>& failures) {
  std::vector<std::string> out;
  for (const auto& f : failures) out.push_back(f.message);
  return out;
}

CheckOutcome schema(const CheckInput& in) {
  std::vector<std::string> f = in.schema_problems;
  for (auto& m : messages(checks::check_schema(in.text))) f.push_back(std::move(m));
  for (auto& m : messages(checks::check_lengths(in.annotation, in.rules.limits))) f.push_back(std::move(m));
  return {true, f};
}
CheckOutcome direction(const CheckInput& in) { return {true, messages(checks::check_direction(in.text, in.ctx.table))}; }
CheckOutcome object_source(const CheckInput& in) {
  return {true, messages(checks::check_object_source(in.text, in.ctx.table))};
}
CheckOutcome target_separation(const CheckInput& in) {
  return {true, messages(checks::check_target_separation(in.text, in.rules))};
}
CheckOutcome future_exclusion(const CheckInput& in) {
  return {true, messages(checks::check_future_exclusion(in.text, in.rules))};
}

// L3 rule-computed templates: the drafted answer and reason agree with the recomputed answer.
CheckOutcome rule_answer(const CheckInput& in) {
  if (in.layer != "L3" || !in.tpl || !in.item || !in.tpl->rule_computed()) return {false, {}};
  const json& a = in.annotation;
  std::vector<std::string> msgs;
  const std::string final_answer = text_of(a, "answer");
  const std::string drafted = a.contains("drafted_answer") ? text_of(a, "drafted_answer") : final_answer;
  if (!answer_agrees(*in.tpl, drafted, final_answer))
    msgs.push_back("the records give \"" + final_answer + "\" but the draft answered \"" + drafted +
                   "\"; the reason must support \"" + final_answer + "\"");
  // A reason naming another option and not the recomputed one argues against it.
  if (in.tpl->answer_form == "option") {
    const std::string reason = " " + lower_alnum(text_of(a, "reason")) + " ";
    const bool names_final = reason.find(" " + lower_alnum(final_answer) + " ") != std::string::npos;
    for (const auto& opt : in.tpl->options)
      if (lower_alnum(opt) != lower_alnum(final_answer) && !names_final &&
          reason.find(" " + lower_alnum(opt) + " ") != std::string::npos)
        msgs.push_back("the reason says \"" + opt + "\" but the records give \"" + final_answer + "\"");
  }
  return {true, msgs};
}

constexpr CheckRow kTable[] = {
    {checks::Check::Schema, schema},
    {checks::Check::Direction, direction},
    {checks::Check::ObjectSource, object_source},
    {checks::Check::TargetSeparation, target_separation},
    {checks::Check::FutureExclusion, future_exclusion},
    {checks::Check::RuleAnswer, rule_answer},
    {checks::Check::AnswerForm, check_answer_form},
    {checks::Check::RecordConsistency, check_record_consistency},
};
static_assert(std::size(kTable) == std::size(checks::kAllChecks), "one row per check");

}  // namespace

std::span<const CheckRow> check_table() { return kTable; }

}  // namespace covlm::drafts
