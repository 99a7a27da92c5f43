#include "builder/vlm/chat_reply.h"

#include <nlohmann/json.hpp>

namespace covlm::vlm {
namespace {
using nlohmann::json;

std::string string_or_empty(const json& obj, const char* key) {
  const auto it = obj.find(key);
  return it != obj.end() && it->is_string() ? it->get<std::string>() : std::string();
}

int64_t int_or_minus_one(const json& obj, const char* key) {
  const auto it = obj.find(key);
  return it != obj.end() && it->is_number_integer() ? it->get<int64_t>() : -1;
}
}  // namespace

std::string parse_chat_reply(std::string_view body, ChatReply& out) {
  out = ChatReply{};
  const json doc = json::parse(body, nullptr, /*allow_exceptions=*/false);
  if (doc.is_discarded()) {
    // A server that streams by default (or was told to) answers with server-sent events.
    const size_t first = body.find_first_not_of(" \t\r\n");
    if (first != std::string_view::npos && body.substr(first, 5) == "data:")
      return "the server streamed its reply as server-sent events (\"data: ...\" lines); covlm reads one JSON "
             "reply per request: turn streaming off on the server (covlm never asks for a stream)";
    return "response body is not valid JSON";
  }
  if (!doc.is_object()) return "response body is not a JSON object";
  const auto choices = doc.find("choices");
  if (choices == doc.end() || !choices->is_array() || choices->empty())
    return "response has no choices";
  const json& first = (*choices)[0];
  if (!first.is_object()) return "choices[0] is not an object";
  const auto message = first.find("message");
  if (message == first.end() || !message->is_object()) return "choices[0] has no message";
  const auto content = message->find("content");
  if (content == message->end() || !content->is_string())
    return "choices[0].message.content is missing or not a string";
  out.content = content->get<std::string>();
  out.reasoning_content = string_or_empty(*message, "reasoning_content");
  out.finish_reason = string_or_empty(first, "finish_reason");
  out.model = string_or_empty(doc, "model");
  if (const auto usage = doc.find("usage"); usage != doc.end() && usage->is_object()) {
    out.prompt_tokens = int_or_minus_one(*usage, "prompt_tokens");
    out.completion_tokens = int_or_minus_one(*usage, "completion_tokens");
  }
  return "";
}

std::string parse_error_message(std::string_view body) {
  const json doc = json::parse(body, nullptr, /*allow_exceptions=*/false);
  if (doc.is_object()) {
    if (const auto msg = doc.find("message"); msg != doc.end() && msg->is_string())
      return msg->get<std::string>();
    if (const auto err = doc.find("error"); err != doc.end()) {
      if (err->is_object()) {
        if (const auto msg = err->find("message"); msg != err->end() && msg->is_string())
          return msg->get<std::string>();
      } else if (err->is_string()) {
        return err->get<std::string>();
      }
    }
  }
  if (body.empty()) return "(empty body)";
  constexpr size_t kMax = 300;
  return std::string(body.substr(0, kMax)) + (body.size() > kMax ? "..." : "");
}

}  // namespace covlm::vlm
