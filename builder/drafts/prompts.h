// The drafting prompts and output schemas, kept as data (templates/draft-prompts-v1.json) and
// hashed for provenance, and the prompt texts they give for one item of a frame.
#pragma once

#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "builder/frame/frame_context.h"
#include "builder/layers/templates.h"
#include "builder/rules.h"

namespace covlm::drafts {

struct LayerPrompt {
  std::string schema_name;
  std::string task, inputs;  // lines joined, with {placeholders}
  nlohmann::json schema;
  std::vector<std::string> required;  // the schema's required fields, in order
};

struct PromptSet {
  std::string version, sha256, path;
  std::vector<std::string> image_captions;  // ego, roadside
  std::string common_rules, retry, output;
  std::map<std::string, LayerPrompt> layers;  // L2, L3, L4
  const LayerPrompt& layer(const std::string& name) const;
};

// Throws std::runtime_error naming the file and the field on bad input.
PromptSet load_prompts(const std::filesystem::path& file);
std::filesystem::path default_prompts_path();

// The L2 text as later prompts and the review show it.
std::string scene_description_text(const nlohmann::json& l2);

// The task text of one attempt: everything after the two images. `failures` are the previous
// attempt's check failures (empty on the first attempt); `attempt` counts from 1.
std::string l2_prompt(const PromptSet& p, const FrameContext& ctx, const std::vector<std::string>& failures,
                      int attempt = 1);
std::string l3_prompt(const PromptSet& p, const FrameContext& ctx, const CdqaItem& item, const CdqaTemplate& tpl,
                      const nlohmann::json& l2, const std::vector<std::string>& failures, int attempt = 1,
                      const TemplateSet* templates = nullptr);
std::string l4_prompt(const PromptSet& p, const FrameContext& ctx, const Rules& rules, const nlohmann::json& l2,
                      const std::vector<std::string>& failures, int attempt = 1);

// Neutral tokens in a rule answer replaced by released ids (the L3 record speaks in [E#]/[I#]),
// as the one-line answer the record shows.
std::string released_answer_text(const FrameContext& ctx, const CdqaItem& item);

}  // namespace covlm::drafts
