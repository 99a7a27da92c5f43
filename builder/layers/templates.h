// The CDQA annotation catalog (16 templates) and the evaluation bundle (5 objective tasks and
// 2 diagnostics), loaded from templates/ at run time and hashed for provenance.
#pragma once

#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "builder/layers/conditions.h"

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
  std::vector<Condition> conditions;    // valid, ego_only, blank, shuffled
  std::string grounding_rule, response_rule;

  const CdqaTemplate* find(const std::string& id) const;
  // Counts read from the loaded files (no module re-spells the paper's 16 / 8 / 5 / 2 / 7).
  int rule_computed_count() const;
  int scored_count() const;
  int diagnostic_count() const;
};

// The paper's catalog (Appendix B): the one place its shape is stated; load_templates() checks a
// templates file against it.
struct CatalogShape {
  int templates = 16, rule_computed = 8, scored = 5, diagnostic = 2, tasks = 7;
};
inline constexpr CatalogShape kPaperCatalog{};

// Reads dir/cdqa-templates-v1.json and dir/cdqa-eval-bundle-v1.json; throws naming the file and
// field on bad input, and checks the catalog's invariants (kPaperCatalog, every eval task naming
// a template, every rule-computed template having a rule-answer function, every condition one
// of the four).
TemplateSet load_templates(const std::filesystem::path& dir);

}  // namespace covlm
