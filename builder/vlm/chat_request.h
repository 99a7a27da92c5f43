// One chat-completions request as the drafting stage sees it, and the exact JSON body the
// server receives (docs/vlm-client.md, ../shared/spec/vlm-server-api.md).
#pragma once

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

namespace covlm::vlm {

// A text part, or an image part holding a data URL ("data:image/jpeg;base64,...") or a bare
// base64 JPEG (the prefix is added when the body is built). Images are shared, not copied:
// thousands of queued requests point at the encoder cache's strings.
struct ContentPart {
  enum class Kind { Text, Image };
  Kind kind = Kind::Text;
  std::string text;
  std::shared_ptr<const std::string> image;
};

ContentPart text_part(std::string text);
ContentPart image_part(std::string data_url_or_base64);
ContentPart image_part(std::shared_ptr<const std::string> data_url_or_base64);

struct Request {
  std::string caller_id;              // the caller's name for it (an item id); echoed in the Result
  std::vector<ContentPart> parts;     // interleaved text and images, in order
  std::string schema_json;            // JSON Schema text; empty: no response_format
  std::string schema_name = "draft";  // response_format.json_schema.name ([A-Za-z0-9_-]{1,64})
  std::optional<int> max_tokens;      // overrides ClientConfig::max_tokens
  std::optional<int64_t> seed;        // overrides ClientConfig::seed
  // Requests that start with the same images share a key (affinity.h): they go to the server
  // that already holds that prefix. Not part of the body. "" for none.
  std::string affinity_key;
};

// The sampling parameters a request is sent with, after overrides; stored with every draft.
struct Sampling {
  std::string model;
  double temperature = 0.0;
  int64_t seed = 0;
  int max_tokens = 0;
  std::string extra_body;  // a JSON object whose members are set in the body last; "" for none
};

// Throws std::invalid_argument (naming the caller id) for an empty request, an image part
// without data, a schema that is not a JSON object, or a bad schema name.
void validate_request(const Request& request);

// The body of POST {base}/v1/chat/completions: one user message whose content is the parts in
// order, temperature, seed, max_tokens and, with a schema, response_format json_schema strict;
// then the members of sampling.extra_body (they may replace any field but model and messages,
// which the client refuses when it is configured).
std::string build_chat_body(const Sampling& sampling, const Request& request);

}  // namespace covlm::vlm
