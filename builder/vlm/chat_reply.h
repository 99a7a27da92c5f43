// Reading what the server sent back: the success body (choices[0].message.content and friends)
// and the two error-body shapes (flat, vLLM before 0.10.1; nested, OpenAI style).
#pragma once

#include <cstdint>
#include <string>
#include <string_view>

namespace covlm::vlm {

struct ChatReply {
  std::string content;            // choices[0].message.content
  std::string finish_reason;      // "stop", "length", ... ("" when absent or null)
  std::string model;              // the model the server says answered
  std::string reasoning_content;  // choices[0].message.reasoning_content, when a server adds it
  int64_t prompt_tokens = -1;     // usage.*; -1 when absent
  int64_t completion_tokens = -1;
};

// Parses a 2xx body into `out`. Returns "" on success, else why the body is unusable (not
// JSON, no choices, no string content).
std::string parse_chat_reply(std::string_view body, ChatReply& out);

// The server's message from an error body: `message` of the flat shape, `error.message` of the
// nested one, a bare string `error`, else the body's first 300 bytes (or "(empty body)").
std::string parse_error_message(std::string_view body);

}  // namespace covlm::vlm
