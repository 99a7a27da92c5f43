#include "builder/drafts/prompts.h"

#include <fstream>
#include <sstream>
#include <stdexcept>

#include "builder/layers/layer.h"
#include "builder/paths.h"
#include "builder/util/sha256.h"

namespace covlm::drafts {
namespace {

using json = nlohmann::json;

std::string join_lines(const json& j, const std::string& file, const std::string& field) {
  if (j.is_string()) return j.get<std::string>();
  if (!j.is_array()) throw std::runtime_error(file + ": field '" + field + "': expected a string or a list of strings");
  std::string s;
  for (const auto& line : j) {
    if (!line.is_string()) throw std::runtime_error(file + ": field '" + field + "': expected a list of strings");
    s += line.get<std::string>() + "\n";
  }
  if (!s.empty()) s.pop_back();
  return s;
}

const json& need(const json& j, const char* key, const std::string& file, const std::string& where) {
  if (!j.is_object() || !j.contains(key))
    throw std::runtime_error(file + ": missing field '" + where + (where.empty() ? "" : ".") + key + "'");
  return j.at(key);
}

std::string fill(std::string text, const std::map<std::string, std::string>& vars) {
  for (const auto& [k, v] : vars) {
    const std::string pat = "{" + k + "}";
    for (size_t pos = 0; (pos = text.find(pat, pos)) != std::string::npos; pos += v.size()) text.replace(pos, pat.size(), v);
  }
  return text;
}

// The attempt number is part of the text: an attempt whose failures repeat the previous one's
// must not be the same request, or the cache would replay the answer that failed.
std::string failures_block(const PromptSet& p, const std::vector<std::string>& failures, int attempt) {
  if (failures.empty()) return "";
  std::string list;
  for (const auto& f : failures) list += "- " + f + "\n";
  list.pop_back();
  return "\n\n" + fill(p.retry, {{"failure_list", list}, {"attempt", std::to_string(attempt)}});
}

std::string assemble(const PromptSet& p, const LayerPrompt& lp, const std::map<std::string, std::string>& vars,
                     const std::vector<std::string>& failures, int attempt) {
  std::string text = fill(lp.task, vars) + "\n\n" + fill(lp.inputs, vars) + "\n\nRules:\n" + p.common_rules;
  text += failures_block(p, failures, attempt);
  text += "\n\n" + fill(p.output, {{"schema", lp.schema.dump()}});
  return text;
}

// A JSON value with neutral tokens replaced by released ids.
json to_released(const FrameContext& ctx, const json& v) {
  if (v.is_string()) {
    if (const IdentifiedObject* o = ctx.by_token(v.get<std::string>())) return o->id;
    return v;
  }
  if (v.is_array()) {
    json out = json::array();
    for (const auto& e : v) out.push_back(to_released(ctx, e));
    return out;
  }
  return v;
}

}  // namespace

const LayerPrompt& PromptSet::layer(const std::string& name) const {
  auto it = layers.find(name);
  if (it == layers.end()) throw std::runtime_error(path + ": no prompt for layer " + name);
  return it->second;
}

std::filesystem::path default_prompts_path() { return templates_dir() / "draft-prompts-v1.json"; }

PromptSet load_prompts(const std::filesystem::path& file) {
  const std::string f = file.string();
  std::ifstream in(file, std::ios::binary);
  if (!in) throw std::runtime_error(f + ": cannot open the prompts file");
  std::stringstream ss;
  ss << in.rdbuf();
  const std::string bytes = ss.str();
  json j;
  try {
    j = json::parse(bytes);
  } catch (const json::parse_error& e) {
    throw std::runtime_error(f + ": not valid JSON: " + e.what());
  }
  PromptSet p;
  p.path = f;
  p.sha256 = sha256_hex(bytes);
  p.version = need(j, "prompts_version", f, "").get<std::string>();
  p.image_captions = need(j, "image_captions", f, "").get<std::vector<std::string>>();
  if (p.image_captions.size() != 2) throw std::runtime_error(f + ": field 'image_captions': expected 2 captions (ego, roadside)");
  p.common_rules = join_lines(need(j, "common_rules", f, ""), f, "common_rules");
  p.retry = join_lines(need(j, "retry", f, ""), f, "retry");
  p.output = join_lines(need(j, "output", f, ""), f, "output");
  for (const Layer layer : kDraftedLayers) {
    const std::string name(layer_name(layer));
    const json& l = need(need(j, "layers", f, ""), name.c_str(), f, "layers");
    const std::string where = "layers." + name;
    LayerPrompt lp;
    lp.schema_name = need(l, "schema_name", f, where).get<std::string>();
    lp.task = join_lines(need(l, "task", f, where), f, where + ".task");
    lp.inputs = join_lines(need(l, "inputs", f, where), f, where + ".inputs");
    lp.schema = need(l, "schema", f, where);
    const json& req = need(lp.schema, "required", f, where + ".schema");
    for (const auto& r : req) {
      if (!r.is_string() || !lp.schema.at("properties").contains(r.get<std::string>()))
        throw std::runtime_error(f + ": field '" + where + ".schema.required': every entry must name a property");
      lp.required.push_back(r.get<std::string>());
    }
    p.layers[name] = std::move(lp);
  }
  return p;
}

std::string scene_description_text(const json& l2) {
  auto get = [&](const char* k) { return l2.contains(k) && l2[k].is_string() ? l2[k].get<std::string>() : ""; };
  return "Ego view: " + get("ego_view") + "\nRoadside view: " + get("roadside_view") +
         "\nComplementary observations: " + get("complementary_observations");
}

std::string l2_prompt(const PromptSet& p, const FrameContext& ctx, const std::vector<std::string>& failures, int attempt) {
  return assemble(p, p.layer("L2"), {{"records", records_text(ctx)}}, failures, attempt);
}

std::string released_answer_text(const FrameContext& ctx, const CdqaItem& item) {
  const json a = to_released(ctx, item.rule_answer);
  if (a.is_string()) return a.get<std::string>();
  if (a.is_object() && a.contains("id")) {  // critical roadside object: id and factor
    const std::string id = a.value("id", "");
    return (id.empty() ? std::string("N/A") : "[" + id + "]") + (a.contains("factor") ? ": " + a.value("factor", "") : "");
  }
  if (a.is_array()) {
    if (a.empty()) return "[]";
    std::string s;
    for (size_t i = 0; i < a.size(); ++i) s += (i ? ", [" : "[") + a[i].get<std::string>() + "]";
    return s;
  }
  return a.dump();
}

std::string l3_prompt(const PromptSet& p, const FrameContext& ctx, const CdqaItem& item, const CdqaTemplate& tpl,
                      const json& l2, const std::vector<std::string>& failures, int attempt,
                      const TemplateSet* templates) {
  std::string form, options;
  if (tpl.answer_form == "option") {
    form = "one of the options";
    options = "\nOptions: ";
    for (size_t i = 0; i < tpl.options.size(); ++i) options += (i ? "; " : "") + tpl.options[i];
  } else if (tpl.answer_form == "token_list") {
    form = "a list of object ids in brackets, for example [E1], [I2]; write [] for none";
  } else if (tpl.answer_form == "distance") {
    form = "a distance such as \"7.3 m\", or N/A";
  } else if (tpl.answer_form == "token_and_factor" || tpl.answer_form == "token_and_text") {
    form = "an object id in brackets, then a short explanation; N/A when there is none";
  } else if (const CdqaTemplate* choice = templates ? templates->find("maneuver_choice") : nullptr) {
    // unsafe_maneuvers: answer_form holds the list to the maneuver options' texts.
    form = "those of the maneuvers below that would be unsafe, separated by commas, or None";
    options = "\nOptions: ";
    for (size_t i = 0; i < choice->options.size(); ++i) options += (i ? "; " : "") + choice->options[i];
  } else {
    form = "a short list, or None";
  }
  // Rule-computed templates get the facts the answer follows from, never the answer itself: a
  // drafted answer that disagrees with the recomputed one shows a reason that needs redrafting.
  std::string facts;
  if (tpl.rule_computed() && item.rule_fields.is_object()) {
    json shown = json::object();
    for (const auto& [k, v] : item.rule_fields.items())
      if (k != "token" && k != "option") shown[k] = to_released(ctx, v);
    facts = "Facts from the records: " + shown.dump();
  }
  if (!item.eligible && !item.exclusion_reason.empty())
    facts += std::string(facts.empty() ? "" : "\n") + "Note: " + item.exclusion_reason + ".";
  return assemble(p, p.layer("L3"),
                  {{"question", item.question_released},
                   {"answer_form", form},
                   {"options", options},
                   {"scene_description", scene_description_text(l2)},
                   {"records", records_text(ctx)},
                   {"facts", facts}},
                  failures, attempt);
}

std::string l4_prompt(const PromptSet& p, const FrameContext& ctx, const Rules& rules, const json& l2,
                      const std::vector<std::string>& failures, int attempt) {
  return assemble(p, p.layer("L4"),
                  {{"scene_description", scene_description_text(l2)},
                   {"critical_objects", records_text(critical_objects(ctx, rules.l4))},
                   {"recorded_behaviour", ctx.plan ? recorded_behaviour_text(*ctx.plan) : "unavailable"}},
                  failures, attempt);
}

}  // namespace covlm::drafts
