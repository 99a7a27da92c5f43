// The five checks of the paper's annotation-validation table (Appendix A), applied to every
// draft (rules-v1 "Checks that gate review"): schema and field completeness, direction
// consistency, object-source consistency, structured-target separation, future-target exclusion.
#pragma once

#include <map>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "builder/rules.h"

namespace covlm::checks {

// Every check a draft can be held to, in the order they are run, recorded and reported: the
// five text checks of every layer, then the three of an L3 answer (rule_answer for the
// rule-computed templates; answer_form; record_consistency from rules-v2 on). What runs each
// one is the drafts module's check table (builder/drafts/check_table.h).
enum class Check { Schema, Direction, ObjectSource, TargetSeparation, FutureExclusion, RuleAnswer, AnswerForm, RecordConsistency };
inline constexpr Check kAllChecks[] = {Check::Schema,          Check::Direction,  Check::ObjectSource,
                                       Check::TargetSeparation, Check::FutureExclusion, Check::RuleAnswer,
                                       Check::AnswerForm,       Check::RecordConsistency};
// schema, direction, object_source, target_separation, future_exclusion, rule_answer, answer_form,
// record_consistency
std::string_view check_name(Check c);

struct Failure {
  Check check;
  std::string message;  // what is wrong, quoting the offending text
};

// What a released identifier refers to, from the frame's catalog and L1 records.
struct ObjectRef {
  std::string source;        // both, ego_only, infra_only
  std::string position_bin;  // front, front_left, ..., overlap
};
// Released ids ("E1", "I3") -> their object.
using ObjectTable = std::map<std::string, ObjectRef>;

// A draft's free text, field by field, plus what its schema requires.
struct DraftText {
  std::string layer;                           // L2, L3, L4
  std::map<std::string, std::string> fields;   // field name -> text
  std::vector<std::string> required_fields;    // must exist and be non-empty
};

// Direction words about one object that contradict its position bin ("[I2] on the left" for an
// object on the right). Only clauses that name exactly one object are judged.
std::vector<Failure> check_direction(const DraftText& d, const ObjectTable& objects);
// Every [E#]/[I#] exists and has that source (E: ego-grounded, I: roadside-only).
std::vector<Failure> check_object_source(const DraftText& d, const ObjectTable& objects);
// No structured target lines (Part 4, Action:, Command:, Waypoints:) in the text.
std::vector<Failure> check_target_separation(const DraftText& d, const Rules& rules);
// No future-target leak: forbidden phrases and serialized coordinate lists.
std::vector<Failure> check_future_exclusion(const DraftText& d, const Rules& rules);
std::vector<Failure> check_schema(const DraftText& d);
// Every string of the stored annotation within the rules' text limit (schema failures).
std::vector<Failure> check_lengths(const nlohmann::json& annotation, const FieldLimits& limits);

// All five, in table order.
std::vector<Failure> run_checks(const DraftText& d, const ObjectTable& objects, const Rules& rules);

// The released ids a text mentions ("[E2]", "E2" inside brackets), in order of appearance.
std::vector<std::string> mentioned_ids(const std::string& text);

}  // namespace covlm::checks
