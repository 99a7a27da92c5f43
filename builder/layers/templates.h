// The CDQA annotation catalog (16 templates) and the evaluation bundle (5 objective tasks and
// 2 diagnostics), loaded from templates/ at run time and hashed for provenance.
#pragma once

#include <filesystem>
#include <map>
#include <string>
#include <vector>

namespace covlm {

struct CdqaTemplate {
  std::string id, name, group, question, answer_form, use, answer_source, eval_task;
  std::vector<std::string> options;
  std::vector<std::string> objects;  // slots: O_a, O_b, O_c, O_r
  bool rule_computed() const { return answer_source == "rule"; }
  bool scored() const { return use == "scored"; }
  bool diagnostic() const { return use == "diagnostic"; }
};

struct EvalTask {
  std::string id, kind, template_id, question, answer_format;
  std::vector<std::string> options;  // "A. Closer", ...
  std::map<std::string, std::string> option_definitions;
};

struct TemplateSet {
  std::string templates_version, templates_sha256;
  std::string bundle_version, bundle_sha256;
  std::vector<CdqaTemplate> templates;  // catalog order
  std::vector<EvalTask> tasks;          // bundle order
  std::vector<std::string> conditions;  // valid, ego_only, blank, shuffled
  std::string grounding_rule, response_rule;

  const CdqaTemplate* find(const std::string& id) const;
};

// Reads dir/cdqa-templates-v1.json and dir/cdqa-eval-bundle-v1.json; throws naming the file and
// field on bad input, and checks the catalog's invariants (16 templates, 8 rule-computed, 5
// scored, 2 diagnostics, every eval task naming a template).
TemplateSet load_templates(const std::filesystem::path& dir);

}  // namespace covlm
