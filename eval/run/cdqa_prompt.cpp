#include "eval/run/cdqa_prompt.h"

#include <cstdio>
#include <stdexcept>

#include "builder/layers/cdqa.h"

namespace covlm::evalrun {
namespace {

using json = nlohmann::json;

std::string str(const json& j, const char* key) {
  const auto it = j.find(key);
  return it != j.end() && it->is_string() ? it->get<std::string>() : std::string();
}

std::string number(const json& v) {
  if (!v.is_number()) return v.dump();
  char b[32];
  std::snprintf(b, sizeof b, "%.1f", v.get<double>());
  return std::string(b) == "-0.0" ? "0.0" : b;  // the catalog rounds to 0.1 m; -0.0 reads as odd
}

}  // namespace

std::string cdqa_prompt_text(const json& b, const std::string& where) {
  const auto tasks = b.find("tasks");
  const auto catalog = b.find("catalog");
  if (tasks == b.end() || !tasks->is_array() || tasks->empty())
    throw std::runtime_error(where + ": field 'tasks': expected a non-empty array of questions");
  if (catalog == b.end() || !catalog->is_array())
    throw std::runtime_error(where + ": field 'catalog': expected an array of objects");
  std::string t = str(b, "image_note");
  if (!t.empty()) t += "\n\n";
  t += "Object catalog (neutral tokens; position [x_lateral, y_forward] in metres from the ego vehicle, "
       "lateral positive to the right; current distance):\n";
  // rules-v3's catalog lists the ego side's objects only, and says so when there is none.
  if (catalog->empty())
    t += std::string(str(b, "catalog_scope") == kEgoSideCatalog ? kEmptyEgoSideCatalog : "(no object in this frame)") + "\n";
  for (const auto& o : *catalog) {
    t += str(o, "token") + ": " + str(o, "category");
    if (const auto p = o.find("position"); p != o.end() && p->is_array() && p->size() == 2)
      t += ", position [" + number((*p)[0]) + ", " + number((*p)[1]) + "]";
    if (const auto d = o.find("distance_m"); d != o.end()) t += ", distance " + number(*d) + " m";
    t += "\n";
  }
  if (const std::string g = str(b, "grounding_rule"); !g.empty()) t += "\nGrounding rule: " + g + "\n";
  t += "\nQuestions:\n";
  for (const auto& q : *tasks) {
    const std::string id = str(q, "id");
    if (id.empty()) throw std::runtime_error(where + ": field 'tasks[].id': expected a task id");
    t += "- " + id + ": " + str(q, "question");
    if (const auto opts = q.find("options"); opts != q.end() && opts->is_array()) {
      std::string list;
      for (const auto& o : *opts) list += (list.empty() ? "" : "; ") + (o.is_string() ? o.get<std::string>() : o.dump());
      t += "\n  Options: " + list;
    }
    if (const std::string f = str(q, "answer_format"); !f.empty()) t += "\n  Answer format: " + f;
    if (const auto defs = q.find("option_definitions"); defs != q.end() && defs->is_object()) {
      // In the order of the options, so the definitions read as the options do.
      std::string d;
      for (const auto& o : q.value("options", json::array()))
        if (o.is_string() && defs->contains(o.get<std::string>()))
          d += (d.empty() ? "" : "; ") + o.get<std::string>() + ": " + (*defs)[o.get<std::string>()].get<std::string>();
      if (!d.empty()) t += "\n  Definitions: " + d;
    }
    t += "\n";
  }
  if (const std::string r = str(b, "response_rule"); !r.empty()) t += "\nResponse rule: " + r + "\n";
  std::string keys;
  for (const auto& q : *tasks) keys += (keys.empty() ? "" : ", ") + ("\"" + str(q, "id") + "\": ...");
  t += "Return one JSON object with exactly these keys: {" + keys + "}";
  return t;
}

}  // namespace covlm::evalrun
