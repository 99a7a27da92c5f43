// An asynchronous client for an OpenAI-compatible chat-completions server (vLLM serving
// Qwen3-VL; docs/vlm-client.md). Requests are queued with submit() and run on libcurl's multi
// interface from the caller's thread (poll / run_until_done), at most max_in_flight at a time,
// spread over several endpoints. Each request's Result is delivered exactly once; a request is
// sent again only as a retry after a failed attempt.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "builder/vlm/affinity.h"
#include "builder/vlm/chat_request.h"
#include "builder/vlm/result.h"

namespace covlm::vlm {

struct ClientConfig {
  std::vector<std::string> base_urls{"http://127.0.0.1:8000"};  // {base}/v1/chat/completions
  std::string model;                                            // served model name
  std::string api_key_env;  // NAME of the variable holding the key; "" = no Authorization
  int max_in_flight = 8;    // requests in flight, all endpoints together
  int max_in_flight_per_endpoint = 0;  // 0: only the total cap applies
  double connect_timeout_s = 10;
  double total_timeout_s = 600;      // one attempt, connect to last byte
  // An attempt that has sent and received no byte for this long has stalled: it is aborted and
  // counts as a failure of its endpoint, so give_up_after_s bounds a server that accepts and
  // then hangs as it bounds a dead one. A reply is not streamed, so this must exceed the
  // longest time the model takes to write a whole answer. 0: no watchdog.
  double stall_after_s = 60;
  int max_retries = 5;               // retries after the first attempt, for any retryable failure
  int max_bad_response_retries = 2;  // of those, how many may follow an unusable 200
  double backoff_base_s = 1.0;
  double backoff_cap_s = 60.0;       // a request's wait before its next retry
  double cooldown_cap_s = 10.0;      // an endpoint's circuit-breaker cool-down (a server that
                                     // comes back is tried again within this)
  // When every endpoint has been failing this long (since its last success), the client stops:
  // every request not yet answered is delivered as GaveUp, with each endpoint's last error.
  // 0: never.
  double give_up_after_s = 120.0;
  double retry_after_cap_s = 120.0;               // a server's Retry-After is obeyed up to this
  uint64_t backoff_seed = 0x636f766c6d2d766cULL;  // the jitter RNG's seed
  int max_tokens = 2048;
  int64_t seed = 0;
  double temperature = 0.0;
  // A JSON object merged into every request body (server-specific fields); refused when it
  // sets "model" or "messages", or a field the client cannot honour (extra_body_problem).
  // "" for none.
  std::string extra_body;
  std::string user_agent;  // "" : covlm/<toolkit version>
  bool use_proxy_from_env = false;  // false: http_proxy & co. are ignored; the URL is the peer
  // A request with an affinity key goes to the endpoint that last served the key while that one
  // is healthy and has room (builder/vlm/affinity.h). Off for servers without prefix caching:
  // the least-loaded endpoint always (the prefix report is kept either way).
  bool prefix_affinity = true;
  size_t affinity_keys = 4096;  // keys remembered, least recently used forgotten first
  // One line per failed attempt and per failed request (never the key); unset = silent.
  std::function<void(const std::string&)> log;
};

struct EndpointStats {
  std::string endpoint;  // without credentials
  int64_t attempts = 0;
  int64_t failures = 0;  // retryable failures
  int in_flight = 0;
};

// Why `extra_body` cannot be sent ("" when it can): not a JSON object, or it sets a field covlm
// sets itself (model, messages) or one whose reply covlm cannot read (a stream, several
// choices, tool calls).
std::string extra_body_problem(const std::string& extra_body);

// The sampling a request is sent with: the configuration's, after the request's overrides.
Sampling sampling_for(const ClientConfig& config, const Request& request);

class VlmClient {
 public:
  // Validates the configuration and reads the key (std::invalid_argument / std::runtime_error).
  explicit VlmClient(ClientConfig config);
  ~VlmClient();  // abandons requests still pending; their results are never delivered
  VlmClient(const VlmClient&) = delete;
  VlmClient& operator=(const VlmClient&) = delete;

  // When a request's JSON body is built. On first send it is built by the polling thread, and
  // only the request's shared image parts wait in the queue. Now builds it in the caller's
  // thread, which keeps the work off the event loop for a caller that submits from several
  // threads; the queue then holds whole bodies, so the caller bounds it.
  enum class BuildBody { OnFirstSend, Now };

  // Queues a request (validated here: std::invalid_argument). Safe from any thread; wakes a
  // poll() in progress.
  Ticket submit(Request request, BuildBody when = BuildBody::OnFirstSend);

  // One turn of the event loop: starts what the caps allow, moves transfers, and returns the
  // results finished in this turn, waiting at most max_wait_ms for something to happen.
  // One thread at a time may call poll / run_until_done / run_all.
  std::vector<Result> poll(int max_wait_ms);
  // Polls until every submitted request has been delivered to on_result (including requests
  // submitted by on_result itself).
  void run_until_done(const std::function<void(Result&&)>& on_result);
  // Submits all and returns their results in the same order. Requires nothing else pending.
  std::vector<Result> run_all(std::vector<Request> requests);

  size_t pending() const;                             // submitted and not yet delivered
  // Why the client gave up ("" while it has not): each endpoint's last error. After giving up,
  // every request submitted is delivered as GaveUp without being sent.
  const std::string& gave_up() const;
  // How long every endpoint has been failing (since the latest of their last successes);
  // nullopt while one of them is not failing.
  std::optional<double> failing_for_s() const;
  std::vector<EndpointStats> endpoint_stats() const;  // from the polling thread
  std::vector<PrefixCounts> prefix_counts() const;    // the same, for requests with an affinity key
  const ClientConfig& config() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace covlm::vlm
