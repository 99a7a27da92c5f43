#include "review/window/correction.h"

#include <memory>
#include <stdexcept>

#include <nlohmann/json.hpp>

#include "builder/drafts/evaluate.h"
#include "builder/drafts/prompts.h"
#include "builder/layers/templates.h"
#include "builder/paths.h"
#include "builder/checks/checks.h"
#include "builder/rules.h"
#include "builder/util/json_strict.h"
#include "db/review_db.h"

namespace covlm::review {
namespace {

using json = nlohmann::json;

// What the checks need besides the frame: loaded on the first correction, kept for the process.
struct CheckInputs {
  Rules rules;
  TemplateSet templates;
  drafts::PromptSet prompts;
};

const CheckInputs& check_inputs() {
  static const CheckInputs inputs{load_rules(default_rules_path()), load_templates(templates_dir()),
                                  drafts::load_prompts(drafts::default_prompts_path())};
  return inputs;
}

}  // namespace

namespace {

// The checks' verdict on `content`, or why they could not run (r.error). With expect_version,
// the results are stored with that version (refused when it is no longer current, unless
// any_version: a merge checks the versions it brought in, current or not).
void check_content(db::WorkDb& db, const std::string& item_id, const json& content, const FrameContext* context,
                   CorrectionResult& r, int expect_version, bool any_version = false) {
  try {
    const auto it = db::item_status(db.conn(), item_id);
    if (!it) throw std::runtime_error("unknown item '" + item_id + "'");
    std::unique_ptr<FrameContext> loaded;
    if (!context) {
      for (const auto& f : db.frames())
        if (f.sample_id == it->sample_id) loaded = load_frame_context(db, f);
      if (!loaded) throw std::runtime_error("frame " + it->sample_id + " is not in the work database");
      context = loaded.get();
    }
    const CheckInputs& in = check_inputs();
    const CdqaItem* cdqa = nullptr;
    for (const auto& c : context->cdqa)
      if (c.template_id == it->template_id) cdqa = &c;
    const auto ev = drafts::recheck(it->layer, content, *context, cdqa, in.templates.find(it->template_id), in.prompts,
                                    in.rules, &in.templates);
    if (expect_version > 0) {
      const auto v = any_version ? db::item_version(db.conn(), item_id, expect_version) : db::current_version(db.conn(), item_id);
      if (!v || v->version_no != expect_version)
        throw std::runtime_error("version " + std::to_string(expect_version) + " was superseded before its checks ran");
      db::replace_checks(db.conn(), v->version_id, ev.checks, ev.passed() ? "passed" : "failed_checks");
    }
    r.checked = true;
    r.passed = ev.passed();
    r.checks = ev.checks;
  } catch (const std::exception& e) {
    r.error = e.what();
  }
}

}  // namespace

CorrectionResult run_checks(db::WorkDb& db, const std::string& item_id, const std::string& content_json,
                            const FrameContext* context) {
  CorrectionResult r;
  const json content = json::parse(content_json, nullptr, false);
  if (!content.is_object()) {
    r.error = "the annotation is not a JSON object";
    return r;
  }
  check_content(db, item_id, content, context, r, 0);
  return r;
}

std::vector<std::string> correction_problems(db::WorkDb& db, const std::string& item_id, const std::string& content_json) {
  const json content = json::parse(content_json, nullptr, false);
  if (!content.is_object()) return {"the correction of '" + item_id + "' is not a JSON object"};
  std::vector<std::string> out;
  if (const std::string k = duplicate_json_key(content_json); !k.empty())
    out.push_back("field '" + k + "' is given twice (a JSON object names each field once)");
  for (const auto& f : checks::check_lengths(content, db::field_limits(db.conn()))) out.push_back(f.message);
  const auto cur = db::current_version(db.conn(), item_id);
  const json before = cur ? json::parse(cur->content_json, nullptr, false) : json::object();
  if (!before.is_object()) return out;
  // What the rules computed is not the reviewer's to change: the question and options, the
  // template and where the answer comes from, the rule's answer, and the ids.
  std::vector<std::string> owned = {"question", "options", "template_id", "answer_source", "rule_answer",
                                    "item_id", "sample_id", "id"};
  if (before.value("answer_source", "") == "rule") owned.push_back("answer");
  for (const auto& k : owned) {
    const bool had = before.contains(k), has = content.contains(k);
    if (had != has || (had && before[k] != content[k]))
      out.push_back("field '" + k + "' is computed by the rules and cannot be corrected" +
                    (had ? " (it is " + before[k].dump() + ")" : std::string(" (the draft has none)")));
  }
  return out;
}

CorrectionResult recheck_version(db::WorkDb& db, const std::string& item_id, int version_no) {
  CorrectionResult r;
  r.version_no = version_no;
  const auto v = db::item_version(db.conn(), item_id, version_no);
  if (!v) {
    r.error = "item '" + item_id + "' has no version " + std::to_string(version_no);
    return r;
  }
  const json content = json::parse(v->content_json, nullptr, false);
  if (!content.is_object()) {
    r.error = "version " + std::to_string(version_no) + " of '" + item_id + "' is not a JSON object";
    return r;
  }
  check_content(db, item_id, content, nullptr, r, version_no, /*any_version=*/true);
  return r;
}

CorrectionResult save_correction(db::WorkDb& db, const std::string& item_id, const std::string& reviewer,
                                 const std::string& content_json, const std::string& note,
                                 const FrameContext* context) {
  if (const auto bad = correction_problems(db, item_id, content_json); !bad.empty()) {
    std::string m = "the correction of '" + item_id + "' is refused:";
    for (const auto& b : bad) m += "\n  " + b;
    throw db::ReviewError(m);
  }
  const json content = json::parse(content_json);
  CorrectionResult r;
  r.version_no = db::add_correction(db.conn(), item_id, reviewer, content.dump(), note);
  check_content(db, item_id, content, context, r, r.version_no);
  return r;
}

}  // namespace covlm::review
