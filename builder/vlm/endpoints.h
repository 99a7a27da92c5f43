// Which server an attempt goes to. Several endpoints serve at once; each attempt goes to the one
// with the fewest requests in flight (ties: list order), with two guards that keep a dead or
// overloaded endpoint from eating requests:
//  - a circuit breaker per endpoint: a retryable failure (transport error, 429/5xx) opens it -
//    the endpoint is out of use for a cool-down that grows with its consecutive failures, up to
//    a cap, so a server that comes back is tried again within the cap; then it is half-open
//    (one request in flight, a probe) until something succeeds there, which closes it.
//  - spread: a retry prefers the endpoints that have failed this request least often, and waits
//    for one of them rather than returning to an endpoint that already failed it.
#pragma once

#include <chrono>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

namespace covlm::vlm {

using Clock = std::chrono::steady_clock;

struct Endpoint {
  std::string base_url;  // as configured
  std::string url;       // the chat-completions URL requests are POSTed to
  std::string display;   // base_url without user:password@, for logs and results
  int in_flight = 0;
  int consecutive_failures = 0;
  Clock::time_point cooldown_until{};
  int64_t attempts = 0;  // attempts started here
  int64_t failures = 0;  // retryable failures here
  Clock::time_point healthy_at{};  // its last success; its first attempt before any
  std::string last_error;          // of its latest retryable failure
  bool stopped = false;            // refused our credentials (401/403): never asked again
};

// "{base}/v1/chat/completions"; a base already ending in /v1 gets "/chat/completions".
// Throws std::invalid_argument unless the base starts with http:// or https://.
std::string chat_completions_url(const std::string& base_url);
std::string without_credentials(const std::string& url);

class EndpointPool {
 public:
  EndpointPool(const std::vector<std::string>& base_urls, int max_in_flight_each);

  // The endpoint for the next attempt of a request that has failed `failures_here[i]` times at
  // endpoint i (empty: never failed), or -1 when it should wait.
  int pick(const std::vector<uint16_t>& failures_here, Clock::time_point now) const;
  // Whether endpoint i could take that attempt now and is healthy: not cooling down, not on
  // probation, room under its cap, and among the endpoints the request has failed least.
  bool can_take(int i, const std::vector<uint16_t>& failures_here, Clock::time_point now) const;
  // The earliest end of a cool-down after `now`, if any endpoint is cooling down.
  std::optional<Clock::time_point> next_cooldown_end(Clock::time_point now) const;

  void started(int i);
  void succeeded(int i);  // the server answered (even with a non-retryable error)
  void failed(int i, Clock::time_point now, double cooldown_s, std::string error = {});  // a retryable failure
  void finished_without_verdict(int i);  // e.g. an unusable 200: neither healthy nor failing
  // The server refused the request's credentials (401/403): no attempt goes there again, and it
  // counts as failing for good. `error` is why.
  void stop(int i, std::string error);
  bool all_stopped() const;

  // When every endpoint is failing (its latest verdict a retryable failure), the moment all of
  // them will have been failing for `seconds` since their last success; nullopt otherwise.
  std::optional<Clock::time_point> all_failing_until(double seconds) const;
  // "HTTP 503 from http://a:8000: ...; no HTTP answer from http://b:8000: ...": each endpoint's
  // last error (which names its endpoint), or the endpoint and "no error".
  std::string last_errors() const;

  const std::vector<Endpoint>& endpoints() const { return endpoints_; }
  int consecutive_failures(int i) const {
    return endpoints_[static_cast<size_t>(i)].consecutive_failures;
  }

 private:
  int capacity(const Endpoint& e, Clock::time_point now) const;
  int fewest_failures(const std::vector<uint16_t>& failures_here, Clock::time_point now) const;

  std::vector<Endpoint> endpoints_;
  int max_in_flight_each_;
};

}  // namespace covlm::vlm
