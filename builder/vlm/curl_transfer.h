// One HTTP attempt as a libcurl easy handle: the options every attempt is sent with, and what a
// curl failure means for the retry policy. Internal to the client.
#pragma once

#include <curl/curl.h>

#include <array>
#include <string>

#include "builder/vlm/endpoints.h"
#include "builder/vlm/result.h"

namespace covlm::vlm {

struct TransferOptions {
  long connect_timeout_ms = 0;
  long total_timeout_ms = 0;
  bool use_proxy_from_env = false;
};

// Owns its easy handle; the body and header list it points at must outlive it.
struct Transfer {
  Ticket ticket = 0;
  int endpoint = -1;
  CURL* easy = nullptr;
  std::string response;
  std::array<char, CURL_ERROR_SIZE> error{};
  Clock::time_point start{};
  // The stall watchdog's clock: the attempt's start, then every byte sent or received.
  Clock::time_point last_byte{};
  curl_off_t bytes_down = 0, bytes_up = 0;
  bool got_headers = false;

  Transfer() = default;
  Transfer(const Transfer&) = delete;
  Transfer& operator=(const Transfer&) = delete;
  ~Transfer();
};

// Sets up `t.easy` to POST `body` to `url`. Throws std::runtime_error if curl cannot.
void prepare_transfer(Transfer& t, const std::string& url, const std::string& body,
                      curl_slist* headers, const TransferOptions& options);

// Failures that a later attempt may not repeat: refused, timed out, dropped, name lookup.
// Not: a malformed URL, an unsupported protocol, a certificate that does not verify.
bool is_retryable_curl_code(CURLcode code);
std::string describe_curl_failure(CURLcode code, const char* error_buffer);

long http_status_of(CURL* easy);
// The server's Retry-After in seconds (libcurl parses both forms), or -1 when absent.
double retry_after_s_of(CURL* easy);

}  // namespace covlm::vlm
