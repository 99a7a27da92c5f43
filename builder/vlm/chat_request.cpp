#include "builder/vlm/chat_request.h"

#include <algorithm>
#include <array>

#include <nlohmann/json.hpp>
#include <stdexcept>

namespace covlm::vlm {
namespace {
using nlohmann::json;

constexpr std::string_view kJpegDataPrefix = "data:image/jpeg;base64,";

bool valid_schema_name(const std::string& name) {
  if (name.empty() || name.size() > 64) return false;
  for (char c : name) {
    const bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') ||
                    c == '_' || c == '-';
    if (!ok) return false;
  }
  return true;
}

std::string image_url(const std::string& data) {
  if (data.rfind("data:", 0) == 0) return data;
  std::string url;
  url.reserve(kJpegDataPrefix.size() + data.size());
  url.append(kJpegDataPrefix).append(data);
  return url;
}

[[noreturn]] void reject(const Request& request, const std::string& why) {
  throw std::invalid_argument("vlm request '" + request.caller_id + "': " + why);
}
}  // namespace

ContentPart text_part(std::string text) {
  ContentPart p;
  p.kind = ContentPart::Kind::Text;
  p.text = std::move(text);
  return p;
}

ContentPart image_part(std::string data_url_or_base64) {
  return image_part(std::make_shared<const std::string>(std::move(data_url_or_base64)));
}

ContentPart image_part(std::shared_ptr<const std::string> data_url_or_base64) {
  ContentPart p;
  p.kind = ContentPart::Kind::Image;
  p.image = std::move(data_url_or_base64);
  return p;
}

void validate_request(const Request& request) {
  if (request.parts.empty()) reject(request, "no content parts");
  for (const auto& part : request.parts)
    if (part.kind == ContentPart::Kind::Image && (!part.image || part.image->empty()))
      reject(request, "image part without data");
  if (!request.schema_json.empty()) {
    const json schema = json::parse(request.schema_json, nullptr, /*allow_exceptions=*/false);
    if (!schema.is_object()) reject(request, "schema_json is not a JSON object");
    if (!valid_schema_name(request.schema_name))
      reject(request, "schema_name must match [A-Za-z0-9_-]{1,64}");
  }
  if (request.max_tokens && *request.max_tokens <= 0) reject(request, "max_tokens must be > 0");
}

namespace {

// Characters a data URL of base64 may hold; none of them needs escaping inside a JSON string.
bool json_safe_url(const std::string& url) {
  static const auto table = [] {
    std::array<bool, 256> t{};
    for (int c = 'A'; c <= 'Z'; ++c) t[static_cast<size_t>(c)] = true;
    for (int c = 'a'; c <= 'z'; ++c) t[static_cast<size_t>(c)] = true;
    for (int c = '0'; c <= '9'; ++c) t[static_cast<size_t>(c)] = true;
    for (char c : std::string_view("+/=:;,-._")) t[static_cast<unsigned char>(c)] = true;
    return t;
  }();
  return std::all_of(url.begin(), url.end(), [](char c) { return table[static_cast<unsigned char>(c)]; });
}

std::string slot_name(size_t k) { return "covlm-image-slot-" + std::to_string(k); }

}  // namespace

std::string build_chat_body(const Sampling& sampling, const Request& request) {
  validate_request(request);
  // Images go in after serialisation: escaping hundreds of kilobytes of base64 one character at
  // a time was most of the client's CPU, and a data URL never needs escaping. A placeholder is
  // only found as `"url":"slot"`, which a text part cannot produce (its quotes are escaped).
  std::vector<const std::string*> spliced;
  json content = json::array();
  for (const auto& part : request.parts) {
    if (part.kind == ContentPart::Kind::Text) {
      content.push_back({{"type", "text"}, {"text", part.text}});
    } else if (json_safe_url(*part.image)) {
      content.push_back({{"type", "image_url"}, {"image_url", {{"url", slot_name(spliced.size())}}}});
      spliced.push_back(part.image.get());
    } else {
      content.push_back({{"type", "image_url"}, {"image_url", {{"url", image_url(*part.image)}}}});
    }
  }
  json body = {{"model", sampling.model},
               {"messages", json::array({{{"role", "user"}, {"content", std::move(content)}}})},
               {"temperature", sampling.temperature},
               {"seed", sampling.seed},
               {"max_tokens", sampling.max_tokens}};
  if (!request.schema_json.empty()) {
    body["response_format"] = {{"type", "json_schema"},
                               {"json_schema",
                                {{"name", request.schema_name},
                                 {"schema", json::parse(request.schema_json)},
                                 {"strict", true}}}};
  }
  if (!sampling.extra_body.empty()) {
    // Server-specific fields (vLLM's chat_template_kwargs, repetition_penalty, guided_json).
    const json extra = json::parse(sampling.extra_body);
    for (const auto& [k, v] : extra.items())
      if (k != "model" && k != "messages") body[k] = v;
  }
  const std::string skeleton = body.dump();
  if (spliced.empty()) return skeleton;
  size_t total = skeleton.size();
  for (const auto* img : spliced) total += img->size() + kJpegDataPrefix.size();
  std::string out;
  out.reserve(total);
  size_t from = 0;
  for (size_t k = 0; k < spliced.size(); ++k) {
    const std::string mark = "\"url\":\"" + slot_name(k) + "\"";
    const size_t at = skeleton.find(mark, from);
    out.append(skeleton, from, at - from).append("\"url\":\"");
    if (spliced[k]->rfind("data:", 0) != 0) out.append(kJpegDataPrefix);
    out.append(*spliced[k]).append("\"");
    from = at + mark.size();
  }
  out.append(skeleton, from, std::string::npos);
  return out;
}

}  // namespace covlm::vlm
