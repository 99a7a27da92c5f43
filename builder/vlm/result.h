// What the client reports for one request: delivered exactly once, whatever happened.
#pragma once

#include <cstdint>
#include <string>

#include "builder/vlm/chat_request.h"

namespace covlm::vlm {

using Ticket = uint64_t;

enum class ResultStatus {
  Ok,              // 2xx with choices[0].message.content, finish_reason not "length"
  Truncated,       // finish_reason "length": a failed draft; the content is kept, never retried
  HttpError,       // a non-2xx status: not retryable, or retries exhausted
  TransportError,  // no HTTP answer (refused, timed out, dropped) after the retries
  BadResponse,     // 2xx but not JSON / no choices[0].message.content, after the retries
  GaveUp,          // not answered: every endpoint had been failing for give_up_after_s
};

const char* to_string(ResultStatus status);

struct Result {
  Ticket ticket = 0;
  std::string caller_id;
  ResultStatus status = ResultStatus::TransportError;
  long http_code = 0;   // of the last attempt; 0 when it got no HTTP answer
  std::string content;  // choices[0].message.content (Ok and Truncated)
  std::string finish_reason;
  std::string server_model;       // `model` of the response
  std::string reasoning_content;  // when the server adds one
  int64_t prompt_tokens = -1;     // usage; -1 when not reported
  int64_t completion_tokens = -1;
  int attempts = 0;           // HTTP attempts made (1 = no retry)
  std::string endpoint;       // base URL of the last attempt, without credentials
  double elapsed_s = 0;       // first attempt's start to the result, backoff included
  double last_attempt_s = 0;  // duration of the last attempt
  std::string raw_body;       // the last response body, verbatim (for the request cache)
  std::string error;          // "" for Ok; otherwise what went wrong, with the server's message
  Sampling sampling;          // model, temperature, seed, max_tokens as sent
  std::string body_sha256;    // SHA-256 of the exact request body (the prompt hash)
};

}  // namespace covlm::vlm
