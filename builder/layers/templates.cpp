#include "builder/layers/templates.h"

#include <algorithm>
#include <nlohmann/json.hpp>
#include <stdexcept>

#include "builder/layers/cdqa.h"
#include "builder/util/sha256.h"

namespace covlm {
namespace {

using json = nlohmann::json;

json parse_file(const std::filesystem::path& p, std::string& sha) {
  const std::string bytes = read_file_bytes(p);
  sha = sha256_hex(bytes);
  try {
    return json::parse(bytes);
  } catch (const json::parse_error& e) {
    throw std::runtime_error(p.string() + ": malformed JSON: " + e.what());
  }
}

std::string str(const json& j, const std::string& file, const std::string& where, const char* key,
                bool required = true) {
  auto it = j.find(key);
  if (it == j.end()) {
    if (!required) return {};
    throw std::runtime_error(file + ": field '" + where + "." + key + "': missing");
  }
  if (!it->is_string())
    throw std::runtime_error(file + ": field '" + where + "." + key + "': expected a string");
  return it->get<std::string>();
}

std::vector<std::string> strs(const json& j, const std::string& file, const std::string& where,
                              const char* key) {
  auto it = j.find(key);
  if (it == j.end()) return {};
  if (!it->is_array())
    throw std::runtime_error(file + ": field '" + where + "." + key + "': expected an array of strings");
  std::vector<std::string> out;
  for (const auto& e : *it) {
    if (!e.is_string())
      throw std::runtime_error(file + ": field '" + where + "." + key + "': expected an array of strings");
    out.push_back(e.get<std::string>());
  }
  return out;
}

}  // namespace

const CdqaTemplate* TemplateSet::find(const std::string& id) const {
  for (const auto& t : templates)
    if (t.id == id) return &t;
  return nullptr;
}

int TemplateSet::rule_computed_count() const {
  return static_cast<int>(std::count_if(templates.begin(), templates.end(), [](const auto& t) { return t.rule_computed(); }));
}
int TemplateSet::scored_count() const {
  return static_cast<int>(std::count_if(templates.begin(), templates.end(), [](const auto& t) { return t.scored(); }));
}
int TemplateSet::diagnostic_count() const {
  return static_cast<int>(std::count_if(templates.begin(), templates.end(), [](const auto& t) { return t.diagnostic(); }));
}

TemplateSet load_templates(const std::filesystem::path& dir) {
  TemplateSet set;
  const auto tpath = dir / "cdqa-templates-v1.json";
  const auto bpath = dir / "cdqa-eval-bundle-v1.json";
  const std::string tf = tpath.string(), bf = bpath.string();
  const json t = parse_file(tpath, set.templates_sha256);
  const json b = parse_file(bpath, set.bundle_sha256);
  set.templates_version = str(t, tf, "", "templates_version");
  set.bundle_version = str(b, bf, "", "bundle_version");
  if (!t.contains("templates") || !t["templates"].is_array())
    throw std::runtime_error(tf + ": field 'templates': expected an array");
  int rule = 0, scored = 0, diag = 0;
  for (size_t i = 0; i < t["templates"].size(); ++i) {
    const json& e = t["templates"][i];
    const std::string w = "templates[" + std::to_string(i) + "]";
    CdqaTemplate c;
    c.id = str(e, tf, w, "id");
    c.name = str(e, tf, w, "name");
    c.group = str(e, tf, w, "group");
    c.question = str(e, tf, w, "question");
    c.answer_form = str(e, tf, w, "answer_form");
    c.use = str(e, tf, w, "use");
    c.answer_source = str(e, tf, w, "answer_source");
    c.eval_task = str(e, tf, w, "eval_task", false);
    c.options = strs(e, tf, w, "options");
    c.objects = strs(e, tf, w, "objects");
    if (c.use != "scored" && c.use != "diagnostic" && c.use != "unscored")
      throw std::runtime_error(tf + ": field '" + w + ".use': expected scored, diagnostic or unscored");
    if (c.answer_source != "rule" && c.answer_source != "drafted")
      throw std::runtime_error(tf + ": field '" + w + ".answer_source': expected rule or drafted");
    if (c.rule_computed() && !has_rule_answer(c.id))
      throw std::runtime_error(tf + ": field '" + w + ".answer_source': template '" + c.id +
                               "' is rule-computed but the toolkit has no rule answer for it");
    rule += c.rule_computed();
    scored += c.scored();
    diag += c.diagnostic();
    set.templates.push_back(std::move(c));
  }
  const CatalogShape& p = kPaperCatalog;
  if (static_cast<int>(set.templates.size()) != p.templates || rule != p.rule_computed || scored != p.scored ||
      diag != p.diagnostic)
    throw std::runtime_error(tf + ": expected " + std::to_string(p.templates) + " templates with " +
                             std::to_string(p.rule_computed) + " rule-computed, " + std::to_string(p.scored) +
                             " scored and " + std::to_string(p.diagnostic) + " diagnostic (the paper's catalog)");
  const auto names = strs(b, bf, "", "conditions");
  for (size_t i = 0; i < names.size(); ++i)
    set.conditions.push_back(parse_condition_or_throw(names[i], bf + ": field 'conditions[" + std::to_string(i) + "]'"));
  set.grounding_rule = str(b, bf, "", "grounding_rule");
  set.response_rule = str(b, bf, "", "response_rule");
  if (!b.contains("tasks") || !b["tasks"].is_array())
    throw std::runtime_error(bf + ": field 'tasks': expected an array");
  for (size_t i = 0; i < b["tasks"].size(); ++i) {
    const json& e = b["tasks"][i];
    const std::string w = "tasks[" + std::to_string(i) + "]";
    EvalTask k;
    k.id = str(e, bf, w, "id");
    k.kind = str(e, bf, w, "kind");
    k.template_id = str(e, bf, w, "template");
    k.question = str(e, bf, w, "question");
    k.answer_format = str(e, bf, w, "answer_format", false);
    k.options = strs(e, bf, w, "options");
    if (auto it = e.find("option_definitions"); it != e.end() && it->is_object())
      for (const auto& [key, val] : it->items()) k.option_definitions[key] = val.get<std::string>();
    if (!set.find(k.template_id))
      throw std::runtime_error(bf + ": field '" + w + ".template': no template '" + k.template_id + "'");
    set.tasks.push_back(std::move(k));
  }
  if (static_cast<int>(set.tasks.size()) != p.tasks)
    throw std::runtime_error(bf + ": expected " + std::to_string(p.tasks) + " tasks (" + std::to_string(p.scored) +
                             " objective, " + std::to_string(p.diagnostic) + " diagnostic)");
  return set;
}

}  // namespace covlm
