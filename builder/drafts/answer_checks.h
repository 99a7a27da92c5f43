// The two checks of a drafted L3 answer (rules-v2 "Drafted L3 answers"): answer_form (the
// answer has the form its template asks for) and record_consistency (a behaviour or risk
// answer agrees with the object's records); and the recorded facts the offline drafter answers
// from, so its drafts pass them by construction.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "builder/drafts/check_table.h"

namespace covlm::drafts {

CheckOutcome check_answer_form(const CheckInput& in);
CheckOutcome check_record_consistency(const CheckInput& in);

// The templates record_consistency holds to the records.
bool is_behavior_template(const std::string& template_id);  // object_behavior_1 / _2
bool is_risk_template(const std::string& template_id);      // risk_without_roadside / risk_with_roadside

// The behaviour option the object's next 3 s give ("Slow or stop", "Change lane or turn",
// "Accelerate", "Continue") and the figures it follows from; nullopt when the object is not
// observed 3 s later (the check is then not applicable).
struct RecordedBehavior {
  std::string option, why;
};
std::optional<RecordedBehavior> recorded_behavior(const ObjectRecord& o, const RecordConsistencyRules& r);
// Why a risk option contradicts the object's record, or "" when it does not.
std::string risk_inconsistency(const std::string& option, const IdentifiedObject& o, const RecordConsistencyRules& r);

// The released ids of a list answer ("[E1], [I2]", ["E1", "I2"], "[]", "None"), in order;
// nullopt when the text holds anything else.
std::optional<std::vector<std::string>> id_list(const std::string& answer);

}  // namespace covlm::drafts
