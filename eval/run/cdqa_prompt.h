// A CDQA bundle (one row of cdqa_eval/prompts.jsonl) as the text of one user message: the image
// note, the catalog, the grounding rule, the seven questions with their options or answer
// formats, the response rule and the JSON object to return. The paper's backbones get the same
// fields through their chat templates; the wording here is fixed (kCdqaRunPromptVersion), so the
// same bundle always gives the same text and the same request key.
#pragma once

#include <string>

#include <nlohmann/json.hpp>

namespace covlm::evalrun {

// Throws std::runtime_error naming `where` and the field when the bundle lacks tasks or catalog.
std::string cdqa_prompt_text(const nlohmann::json& bundle, const std::string& where);

}  // namespace covlm::evalrun
