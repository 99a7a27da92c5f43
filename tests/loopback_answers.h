// What the loopback model answers a drafting prompt with, shared by the drafting tests and
// bench_drafts: text that passes the checks for L2 and L4, and for L3 an answer in the form the
// question asks (the first option; the question's ids; the first roadside-only object of the
// records), or the answer a retry prompt quotes ("the records give ...") - a model that gets
// the rule-computed answers wrong first and corrects itself when told.
#pragma once

#include <nlohmann/json.hpp>
#include <regex>
#include <string>

namespace covlm::testing {

inline std::string prompt_line(const std::string& text, const std::string& key) {
  const size_t at = text.find("\n" + key);
  if (at == std::string::npos) return "";
  const size_t from = at + 1 + key.size();
  return text.substr(from, text.find('\n', from) - from);
}

inline std::string in_form_l3_answer(const std::string& text) {
  static const std::regex kGive("the records give \\\\?\"([^\"\\\\]*)\\\\?\"");
  std::smatch m;
  if (std::regex_search(text, m, kGive)) return m[1];
  // A rule-computed template (the prompt shows the facts): a generic first answer, wrong.
  if (text.find("Facts from the records:") != std::string::npos) return "Continue";
  const std::string question = prompt_line(text, "Question: "), form = prompt_line(text, "Answer form: ");
  const std::string options = prompt_line(text, "Options: ");
  if (!options.empty()) {
    // Medium risk is consistent with any record; otherwise the first option.
    if (options.find("Medium") != std::string::npos) return "Medium";
    return options.substr(0, options.find(';'));
  }
  static const std::regex kId("\\[([EI][0-9]+)\\]");
  if (form.rfind("a list of object ids", 0) == 0) {
    if (question.find("not visible") != std::string::npos) return "[]";  // the ranking without it
    std::string ids;
    for (auto it = std::sregex_iterator(question.begin(), question.end(), kId); it != std::sregex_iterator(); ++it)
      ids += (ids.empty() ? "" : ", ") + it->str();
    return ids.empty() ? "[]" : ids;
  }
  if (form.rfind("an object id in brackets", 0) == 0) {
    static const std::regex kRoadside("\n\\[(I[0-9]+)\\] ");
    if (std::regex_search(text, m, kRoadside)) return "[" + m[1].str() + "]: it is the nearest roadside-only object";
    return "N/A";
  }
  if (form.rfind("a distance", 0) == 0) return "7.3 m";
  return "None";
}

inline std::string loopback_answer(const std::string& schema, const std::string& text) {
  using nlohmann::json;
  if (schema == "covlm_l2_scene_description")
    return json{{"ego_view", "A signalised intersection in daylight; traffic moves through it."},
                {"roadside_view", "The pole camera overlooks all four arms of the intersection."},
                {"complementary_observations", "The roadside view shows road users beyond the ego's view."}}
        .dump();
  if (schema == "covlm_l4_rationale")
    return json{{"scene_overview", "Clear weather, dry road, moderate traffic."},
                {"critical_objects_v2x", "The nearest road users are tracked from both views."},
                {"decision_reasoning", "The ego keeps a safe gap; the roadside view adds context only."},
                {"trajectory_grounded_infra_role", "context_only"}}
        .dump();
  return json{{"answer", in_form_l3_answer(text)}, {"reason", "The records and the images support this answer."}}.dump();
}

}  // namespace covlm::testing
