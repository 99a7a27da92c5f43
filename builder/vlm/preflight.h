// Before any drafting: does each configured server answer, and does it serve the model? One
// GET {base}/v1/models per URL (OpenAI-compatible servers list their models there), so a wrong
// URL, a stopped server or a misspelt model name stops the run at once with a clear message
// instead of after every request has failed. Servers without the route: skip it.
#pragma once

#include <string>
#include <vector>

#include "builder/vlm/client.h"

namespace covlm::vlm {

// "{base}/v1/models" (a base already ending in /v1 gets "/models").
std::string models_url(const std::string& base_url);

// The model ids one server lists. Throws std::runtime_error naming the URL and what went wrong.
std::vector<std::string> list_models(const std::string& base_url, const ClientConfig& config);

// Every base URL answers and lists config.model; the API-key variable, if named, is set.
// Throws std::runtime_error saying which server failed and how (the key is never in it).
void preflight(const ClientConfig& config);

}  // namespace covlm::vlm
