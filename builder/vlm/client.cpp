#include "builder/vlm/client.h"

#include <curl/curl.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdio>
#include <deque>
#include <limits>
#include <map>
#include <mutex>
#include <stdexcept>
#include <unordered_map>

#include "builder/util/sha256.h"
#include "builder/vlm/api_key.h"
#include "builder/vlm/backoff.h"
#include "builder/vlm/chat_reply.h"
#include "builder/vlm/curl_transfer.h"
#include "builder/vlm/endpoints.h"
#include "covlm/version.h"

#include <nlohmann/json.hpp>

namespace covlm::vlm {
namespace {

using json = nlohmann::json;

struct Job {
  Ticket ticket = 0;
  Request request;  // until the body is built; then its parts are released
  Sampling sampling;
  std::string body;
  std::string body_sha256;
  bool built = false;
  int attempts = 0;
  int bad_responses = 0;
  std::vector<uint16_t> failures_here;  // per endpoint, filled on the first failure
  Clock::time_point first_start{};
  Clock::time_point failed_at{};  // of the last failed attempt, for the real wait before the retry
  double backoff_s = 0;
};

// How one attempt ended, before deciding between a retry and a result.
struct Attempt {
  ResultStatus status = ResultStatus::TransportError;
  long http_code = 0;
  std::string error;
  ChatReply reply;
  bool retryable = false;
  double retry_after_s = -1;  // the server's Retry-After, already capped; -1 when none
  // Refused: the server rejected our credentials; the endpoint is not asked again.
  enum class Verdict { Healthy, Failing, Refused, None } endpoint = Verdict::None;
};

ClientConfig validated(ClientConfig c) {
  auto fail = [](const std::string& why) { throw std::invalid_argument("vlm client: " + why); };
  if (c.model.empty()) fail("model is empty");
  if (c.max_in_flight < 1) fail("max_in_flight must be >= 1");
  if (c.max_in_flight_per_endpoint < 0) fail("max_in_flight_per_endpoint must be >= 0 (0: the total cap only)");
  if (c.max_in_flight_per_endpoint == 0) c.max_in_flight_per_endpoint = c.max_in_flight;
  if (!(c.connect_timeout_s > 0) || !(c.total_timeout_s > 0)) fail("timeouts must be > 0");
  if (c.max_retries < 0 || c.max_bad_response_retries < 0) fail("retry counts must be >= 0");
  if (!(c.backoff_base_s >= 0) || !(c.backoff_cap_s >= 0) || !(c.retry_after_cap_s >= 0))
    fail("backoff base, cap and retry_after_cap must be >= 0");
  if (c.max_tokens < 1) fail("max_tokens must be >= 1");
  if (!std::isfinite(c.temperature) || c.temperature < 0) fail("temperature must be >= 0");
  if (!(c.cooldown_cap_s >= 0)) fail("cooldown_cap_s must be >= 0");
  if (!(c.give_up_after_s >= 0)) fail("give_up_after_s must be >= 0 (0: never)");
  if (!(c.stall_after_s >= 0)) fail("stall_after_s must be >= 0 (0: no watchdog)");
  if (c.affinity_keys < 1) fail("affinity_keys must be >= 1");
  if (!c.extra_body.empty()) {
    if (const std::string why = extra_body_problem(c.extra_body); !why.empty()) fail("extra body: " + why);
    c.extra_body = json::parse(c.extra_body).dump();
  }
  if (c.user_agent.empty()) c.user_agent = std::string("covlm/") + kToolkitVersion;
  return c;
}

long to_ms(double seconds) {
  return std::max(1L, static_cast<long>(std::llround(seconds * 1000.0)));
}

double seconds_between(Clock::time_point a, Clock::time_point b) {
  return std::chrono::duration<double>(b - a).count();
}

Clock::time_point after(Clock::time_point t, double seconds) {
  return t + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(seconds));
}

std::string format_seconds(double s) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.3f", s);
  return buf;
}

// 20 -> "20", 0.25 -> "0.25": a bound as the user wrote it.
std::string format_number(double s) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%g", s);
  return buf;
}

void init_curl_once() {
  static std::once_flag once;
  std::call_once(once, [] {
    if (curl_global_init(CURL_GLOBAL_DEFAULT) != CURLE_OK)
      throw std::runtime_error("vlm client: curl_global_init failed");
  });
}
}  // namespace

std::string extra_body_problem(const std::string& extra_body) {
  const json extra = json::parse(extra_body, nullptr, false);
  if (!extra.is_object()) return "expected a JSON object, e.g. {\"repetition_penalty\": 1.05}";
  for (const char* k : {"model", "messages"})
    if (extra.contains(k)) return std::string("must not set \"") + k + "\" (covlm sets it)";
  const auto set = [&](const char* k) { return extra.contains(k) && !extra[k].is_null(); };
  if (set("stream") && extra["stream"] != false)
    return "\"stream\": covlm reads one JSON reply per request, not a stream of server-sent events (leave it out)";
  if (set("stream_options")) return "\"stream_options\": covlm never asks for a stream (leave it out)";
  if (set("n") && extra["n"] != 1) return "\"n\": covlm reads only the first choice of a reply (leave it out or set 1)";
  for (const char* k : {"tools", "tool_choice", "functions", "function_call"})
    if (set(k))
      return std::string("\"") + k + "\": covlm reads the reply's message content, not tool calls (leave it out)";
  return "";
}

Sampling sampling_for(const ClientConfig& config, const Request& request) {
  Sampling s;
  s.model = config.model;
  s.temperature = config.temperature;
  s.seed = request.seed.value_or(config.seed);
  s.max_tokens = request.max_tokens.value_or(config.max_tokens);
  s.extra_body = config.extra_body;
  return s;
}

const char* to_string(ResultStatus status) {
  switch (status) {
    case ResultStatus::Ok:
      return "ok";
    case ResultStatus::Truncated:
      return "truncated";
    case ResultStatus::HttpError:
      return "http_error";
    case ResultStatus::TransportError:
      return "transport_error";
    case ResultStatus::BadResponse:
      return "bad_response";
    case ResultStatus::GaveUp:
      return "gave_up";
  }
  return "unknown";
}

struct VlmClient::Impl {
  ClientConfig config;
  std::string api_key;
  EndpointPool pool;
  AffinityTable affinity;
  JitterRng rng;
  TransferOptions transfer_options;
  CURLM* multi = nullptr;
  curl_slist* headers = nullptr;

  // Filled by submit() from any thread, drained by the polling thread.
  std::mutex inbox_mutex;
  std::vector<std::unique_ptr<Job>> inbox;
  std::atomic<Ticket> next_ticket{0};
  std::atomic<size_t> pending{0};

  // Polling thread only.
  std::unordered_map<Ticket, std::unique_ptr<Job>> jobs;
  std::deque<Ticket> fresh;        // never sent, in submission order
  std::deque<Ticket> retry_ready;  // backoff over, waiting for an endpoint; served first
  std::multimap<Clock::time_point, Ticket> delayed;  // in backoff
  std::unordered_map<CURL*, std::unique_ptr<Transfer>> transfers;
  int in_flight = 0;
  std::string gave_up;  // why, once every endpoint has been failing for give_up_after_s

  explicit Impl(ClientConfig c)
      : config(validated(std::move(c))),
        api_key(read_api_key(config.api_key_env)),
        pool(config.base_urls, config.max_in_flight_per_endpoint),
        affinity(config.base_urls.size(), config.affinity_keys),
        rng(config.backoff_seed) {
    transfer_options.connect_timeout_ms = to_ms(config.connect_timeout_s);
    transfer_options.total_timeout_ms = to_ms(config.total_timeout_s);
    transfer_options.use_proxy_from_env = config.use_proxy_from_env;
    init_curl_once();
    multi = curl_multi_init();
    if (multi == nullptr) throw std::runtime_error("vlm client: curl_multi_init failed");
    // One header list for every attempt (curl copies nothing; it lives as long as we do).
    headers = curl_slist_append(headers, "Content-Type: application/json");
    // Large bodies would otherwise wait for a 100-continue many servers never send.
    headers = curl_slist_append(headers, "Expect:");
    headers = curl_slist_append(headers, ("User-Agent: " + config.user_agent).c_str());
    if (!api_key.empty())
      headers = curl_slist_append(headers, ("Authorization: Bearer " + api_key).c_str());
    if (headers == nullptr) throw std::runtime_error("vlm client: curl_slist_append failed");
  }

  ~Impl() {
    for (auto& [easy, transfer] : transfers) curl_multi_remove_handle(multi, easy);
    transfers.clear();
    if (multi != nullptr) curl_multi_cleanup(multi);
    curl_slist_free_all(headers);
  }

  void log(const std::string& line) const {
    if (config.log) config.log(redact(line, api_key));
  }

  Ticket submit(Request request, VlmClient::BuildBody when) {
    validate_request(request);
    auto job = std::make_unique<Job>();
    job->ticket = next_ticket++;
    job->sampling = sampling_for(config, request);
    job->request = std::move(request);
    if (when == VlmClient::BuildBody::Now) build(*job);
    const Ticket ticket = job->ticket;
    {
      std::lock_guard<std::mutex> lock(inbox_mutex);
      inbox.push_back(std::move(job));
      ++pending;
    }
    curl_multi_wakeup(multi);
    return ticket;
  }

  static void build(Job& job) {
    job.body = build_chat_body(job.sampling, job.request);
    job.body_sha256 = sha256_hex(job.body);
    job.request.parts.clear();  // the body holds the only copy the transfers need
    job.request.parts.shrink_to_fit();
    job.built = true;
  }

  void drain_inbox() {
    std::vector<std::unique_ptr<Job>> arrived;
    {
      std::lock_guard<std::mutex> lock(inbox_mutex);
      arrived.swap(inbox);
    }
    for (auto& job : arrived) {
      fresh.push_back(job->ticket);
      jobs.emplace(job->ticket, std::move(job));
    }
  }

  void promote_due(Clock::time_point now) {
    while (!delayed.empty() && delayed.begin()->first <= now) {
      retry_ready.push_back(delayed.begin()->second);
      delayed.erase(delayed.begin());
    }
  }

  // Starts an attempt. Should curl refuse the handle (out of memory), the request gets its
  // result now rather than vanish from the queues.
  void start(Job& job, int endpoint, Clock::time_point now, std::vector<Result>& done) {
    try {
      if (!job.built) build(job);
      if (job.first_start == Clock::time_point{}) job.first_start = now;
      auto transfer = std::make_unique<Transfer>();
      transfer->ticket = job.ticket;
      transfer->endpoint = endpoint;
      transfer->start = now;
      prepare_transfer(*transfer, pool.endpoints()[static_cast<size_t>(endpoint)].url, job.body,
                       headers, transfer_options);
      if (curl_multi_add_handle(multi, transfer->easy) != CURLM_OK)
        throw std::runtime_error("vlm client: curl_multi_add_handle failed");
      CURL* easy = transfer->easy;
      transfers.emplace(easy, std::move(transfer));
    } catch (const std::exception& e) {
      Result r = result_of(job, now);
      r.status = ResultStatus::TransportError;
      r.error = std::string("could not start the request: ") + e.what();
      deliver(std::move(r), done);
      return;
    }
    if (job.attempts > 0)
      log("vlm: " + job.request.caller_id + ": attempt " + std::to_string(job.attempts + 1) + "/" +
          std::to_string(config.max_retries + 1) + " to " + pool.endpoints()[static_cast<size_t>(endpoint)].display +
          " after waiting " + format_seconds(seconds_between(job.failed_at, now)) + " s (backoff " +
          format_seconds(job.backoff_s) + " s, then for a server out of cool-down)");
    ++job.attempts;
    ++in_flight;
    pool.started(endpoint);
    affinity.started(job.request.affinity_key, endpoint);
  }

  int pick_for(const Job& job, Clock::time_point now) const {
    return pick_with_affinity(pool, config.prefix_affinity ? &affinity : nullptr, job.request.affinity_key,
                              job.failures_here, now);
  }

  void start_ready(Clock::time_point now, std::vector<Result>& done) {
    for (auto it = retry_ready.begin();
         it != retry_ready.end() && in_flight < config.max_in_flight;) {
      Job& job = *jobs.at(*it);
      const int endpoint = pick_for(job, now);
      if (endpoint < 0) {
        ++it;
        continue;
      }
      it = retry_ready.erase(it);
      start(job, endpoint, now, done);
    }
    while (!fresh.empty() && in_flight < config.max_in_flight) {
      Job& job = *jobs.at(fresh.front());
      const int endpoint = pick_for(job, now);
      if (endpoint < 0) break;
      fresh.pop_front();
      start(job, endpoint, now, done);
    }
  }

  Attempt judge(const Transfer& t, CURLcode code, Job& job, bool stalled) {
    Attempt a;
    const std::string& where = pool.endpoints()[static_cast<size_t>(t.endpoint)].display;
    if (stalled) {
      a.status = ResultStatus::TransportError;
      a.error = "no answer for " + format_number(config.stall_after_s) + " s from " + where + " (" +
                (t.bytes_down > 0 ? "it stalled after " + std::to_string(t.bytes_down) + " bytes of its reply"
                 : t.got_headers  ? "it stalled after the reply's headers"
                                  : "it took the request and sent nothing back") +
                "; --stall-after sets this bound)";
      a.retryable = true;
      a.endpoint = Attempt::Verdict::Failing;
      return a;
    }
    if (code != CURLE_OK) {
      a.status = ResultStatus::TransportError;
      a.error = "no HTTP answer from " + where + ": " + describe_curl_failure(code, t.error.data());
      a.retryable = is_retryable_curl_code(code);
      a.endpoint = a.retryable ? Attempt::Verdict::Failing : Attempt::Verdict::None;
      return a;
    }
    a.http_code = http_status_of(t.easy);
    if (a.http_code >= 200 && a.http_code < 300) {
      const std::string problem = parse_chat_reply(t.response, a.reply);
      if (problem.empty()) {
        a.endpoint = Attempt::Verdict::Healthy;
        if (a.reply.finish_reason == "length") {
          a.status = ResultStatus::Truncated;
          a.error = "finish_reason \"length\": the reply hit max_tokens (" +
                    std::to_string(job.sampling.max_tokens) + ") and is incomplete";
        } else {
          a.status = ResultStatus::Ok;
        }
        return a;
      }
      a.status = ResultStatus::BadResponse;
      a.error = "HTTP " + std::to_string(a.http_code) + " from " + where + ": " + problem;
      a.retryable = job.bad_responses < config.max_bad_response_retries;
      ++job.bad_responses;
      return a;
    }
    a.status = ResultStatus::HttpError;
    a.error = "HTTP " + std::to_string(a.http_code) + " from " + where + ": " +
              parse_error_message(t.response);
    a.retryable = is_retryable_http_status(a.http_code);
    a.endpoint = a.retryable ? Attempt::Verdict::Failing : Attempt::Verdict::Healthy;
    if (a.http_code == 401 || a.http_code == 403) {
      // Every request to it would be refused the same way: the endpoint is stopped at once.
      a.endpoint = Attempt::Verdict::Refused;
      a.error += config.api_key_env.empty()
                     ? " (no API key was sent: name the variable that holds it with --api-key-env; this server is "
                       "not asked again)"
                     : " (the key in $" + config.api_key_env +
                           " was refused: check it, or name another variable with --api-key-env; this server is "
                           "not asked again)";
    } else if (a.http_code == 413) {
      a.error += " (the request body was " + std::to_string(job.body.size()) +
                 " bytes, mostly its images: a smaller --image-budget shrinks them)";
    }
    if (a.retryable) {
      const double server_wait = retry_after_s_of(t.easy);
      if (server_wait >= 0) a.retry_after_s = std::min(server_wait, config.retry_after_cap_s);
    }
    return a;
  }

  void finish_attempt(std::unique_ptr<Transfer> t, CURLcode code, std::vector<Result>& done, bool stalled = false) {
    const Clock::time_point now = Clock::now();
    Job& job = *jobs.at(t->ticket);
    const int e = t->endpoint;
    Attempt a = judge(*t, code, job, stalled);
    --in_flight;
    switch (a.endpoint) {
      case Attempt::Verdict::Healthy:
        pool.succeeded(e);
        break;
      case Attempt::Verdict::Refused:
        if (!pool.endpoints()[static_cast<size_t>(e)].stopped) log("vlm: stopping " + pool.endpoints()[static_cast<size_t>(e)].display + ": " + a.error);
        pool.stop(e, a.error);
        break;
      case Attempt::Verdict::None:
        pool.finished_without_verdict(e);
        break;
      case Attempt::Verdict::Failing: {
        const double cooldown =
            a.retry_after_s >= 0
                ? a.retry_after_s
                : full_jitter_delay_s(pool.consecutive_failures(e) + 1, config.backoff_base_s,
                                      config.cooldown_cap_s, rng);
        pool.failed(e, now, std::min(cooldown, config.cooldown_cap_s), a.error);
        break;
      }
    }
    const std::string& where = pool.endpoints()[static_cast<size_t>(e)].display;
    if (a.retryable && job.attempts <= config.max_retries) {
      const double wait =
          a.retry_after_s >= 0
              ? a.retry_after_s
              : full_jitter_delay_s(job.attempts, config.backoff_base_s, config.backoff_cap_s, rng);
      if (job.failures_here.empty()) job.failures_here.assign(pool.endpoints().size(), 0);
      uint16_t& fails = job.failures_here[static_cast<size_t>(e)];
      if (fails < std::numeric_limits<uint16_t>::max()) ++fails;
      // The wait logged is the one that happens: stated when the retry starts (the backoff,
      // then possibly longer, until an endpoint is out of cool-down).
      log("vlm: " + job.request.caller_id + ": attempt " + std::to_string(job.attempts) + "/" +
          std::to_string(config.max_retries + 1) + " failed: " + a.error);
      job.failed_at = now;
      job.backoff_s = wait;
      delayed.emplace(after(now, wait), job.ticket);
      return;
    }
    Result r = result_of(job, now);
    r.status = a.status;
    r.http_code = a.http_code;
    r.content = std::move(a.reply.content);
    r.finish_reason = std::move(a.reply.finish_reason);
    r.server_model = std::move(a.reply.model);
    r.reasoning_content = std::move(a.reply.reasoning_content);
    r.prompt_tokens = a.reply.prompt_tokens;
    r.completion_tokens = a.reply.completion_tokens;
    r.endpoint = where;
    r.last_attempt_s = seconds_between(t->start, now);
    r.raw_body = std::move(t->response);
    r.error = a.error;
    if (r.status != ResultStatus::Ok && r.status != ResultStatus::Truncated && r.attempts > 1)
      r.error += " (after " + std::to_string(r.attempts) + " attempts)";
    deliver(std::move(r), done);
  }

  Result result_of(const Job& job, Clock::time_point now) const {
    Result r;
    r.ticket = job.ticket;
    r.caller_id = job.request.caller_id;
    r.attempts = job.attempts;
    r.elapsed_s = job.first_start != Clock::time_point{} ? seconds_between(job.first_start, now) : 0.0;
    r.sampling = job.sampling;
    r.body_sha256 = job.body_sha256;
    return r;
  }

  void deliver(Result r, std::vector<Result>& done) {
    if (!api_key.empty()) {
      for (std::string* s : {&r.caller_id, &r.content, &r.finish_reason, &r.server_model,
                             &r.reasoning_content, &r.endpoint, &r.raw_body, &r.error})
        *s = redact(std::move(*s), api_key);
    }
    if (r.status != ResultStatus::Ok && r.status != ResultStatus::GaveUp)  // giving up is said once
      log("vlm: " + r.caller_id + ": " + to_string(r.status) + ": " + r.error);
    jobs.erase(r.ticket);
    --pending;
    done.push_back(std::move(r));
  }

  void collect(std::vector<Result>& done) {
    int queued = 0;
    while (CURLMsg* msg = curl_multi_info_read(multi, &queued)) {
      if (msg->msg != CURLMSG_DONE) continue;
      // The message dies with remove_handle: copy what we need first.
      CURL* easy = msg->easy_handle;
      const CURLcode code = msg->data.result;
      auto node = transfers.extract(easy);
      curl_multi_remove_handle(multi, easy);
      if (node.empty()) continue;
      finish_attempt(std::move(node.mapped()), code, done);
    }
  }

  // The watchdog: an attempt with no byte either way for stall_after_s fails like a timeout.
  std::optional<Clock::time_point> next_stall(const Transfer& t) const {
    if (config.stall_after_s <= 0) return std::nullopt;
    return after(t.last_byte, config.stall_after_s);
  }

  void abort_stalled(std::vector<Result>& done) {
    if (config.stall_after_s <= 0 || transfers.empty()) return;
    const Clock::time_point now = Clock::now();
    std::vector<CURL*> stalled;
    for (const auto& [easy, t] : transfers)
      if (now >= *next_stall(*t)) stalled.push_back(easy);
    for (CURL* easy : stalled) {
      auto node = transfers.extract(easy);
      curl_multi_remove_handle(multi, easy);
      finish_attempt(std::move(node.mapped()), CURLE_OPERATION_TIMEDOUT, done, /*stalled=*/true);
    }
  }

  // Every request not answered yet is delivered as GaveUp: in flight (aborted), in backoff,
  // waiting for an endpoint, never sent.
  void give_up(Clock::time_point now, std::vector<Result>& done) {
    if (gave_up.empty()) {
      if (pool.all_stopped()) {
        gave_up = "every server refused the request's credentials: " + pool.last_errors();
      } else {
        // The time it really was: an attempt that hangs past the bound (no watchdog) ends late.
        const auto since = pool.all_failing_until(0);
        char b[96];
        std::snprintf(b, sizeof b, "every server has failed for %.1f s (give-up bound %s s)",
                      since ? seconds_between(*since, now) : config.give_up_after_s,
                      format_number(config.give_up_after_s).c_str());
        gave_up = std::string(b) + "; last errors: " + pool.last_errors();
      }
      log("vlm: giving up: " + gave_up);
    }
    for (auto& [easy, transfer] : transfers) curl_multi_remove_handle(multi, easy);
    transfers.clear();
    in_flight = 0;
    fresh.clear();
    retry_ready.clear();
    delayed.clear();
    std::vector<Ticket> all;
    for (const auto& [t, job] : jobs) all.push_back(t);
    std::sort(all.begin(), all.end());
    for (Ticket t : all) {
      Result r = result_of(*jobs.at(t), now);
      r.status = ResultStatus::GaveUp;
      r.error = "not answered: " + gave_up;
      deliver(std::move(r), done);
    }
  }

  bool should_give_up(Clock::time_point now) const {
    if (!gave_up.empty()) return false;
    if (pool.all_stopped()) return true;
    if (config.give_up_after_s <= 0) return false;
    const auto until = pool.all_failing_until(config.give_up_after_s);
    return until && now >= *until;
  }

  void step(std::vector<Result>& done) {
    if (!gave_up.empty()) {
      // Nothing is sent any more; what is submitted now is answered at once.
      give_up(Clock::now(), done);
      return;
    }
    int running = 0;
    curl_multi_perform(multi, &running);
    collect(done);
    abort_stalled(done);
    const Clock::time_point now = Clock::now();
    if (should_give_up(now)) {
      give_up(now, done);
      return;
    }
    promote_due(now);
    const int before = in_flight;
    start_ready(now, done);
    if (in_flight != before) {
      curl_multi_perform(multi, &running);
      collect(done);
    }
  }

  // How long poll() may sleep: until the next backoff ends or, with requests waiting for an
  // endpoint, until the next cool-down ends; socket activity and submit() wake it earlier.
  int wait_ms(int max_wait_ms) const {
    const Clock::time_point now = Clock::now();
    Clock::duration wait = std::chrono::milliseconds(std::max(0, max_wait_ms));
    if (!delayed.empty()) wait = std::min(wait, delayed.begin()->first - now);
    if (!fresh.empty() || !retry_ready.empty())
      if (auto end = pool.next_cooldown_end(now)) wait = std::min(wait, *end - now);
    if (config.give_up_after_s > 0)
      if (auto until = pool.all_failing_until(config.give_up_after_s)) wait = std::min(wait, *until - now);
    for (const auto& [easy, t] : transfers)
      if (auto stall = next_stall(*t)) wait = std::min(wait, *stall - now);
    const auto ms = std::chrono::ceil<std::chrono::milliseconds>(wait).count();
    return static_cast<int>(std::max<int64_t>(0, ms));
  }

  std::vector<Result> poll(int max_wait_ms) {
    std::vector<Result> done;
    drain_inbox();
    step(done);
    if (done.empty() && pending > 0) {
      const int wait = wait_ms(max_wait_ms);
      if (wait > 0) curl_multi_poll(multi, nullptr, 0, wait, nullptr);
      drain_inbox();
      step(done);
    }
    return done;
  }
};

VlmClient::VlmClient(ClientConfig config) : impl_(std::make_unique<Impl>(std::move(config))) {}
VlmClient::~VlmClient() = default;

Ticket VlmClient::submit(Request request, BuildBody when) { return impl_->submit(std::move(request), when); }

std::vector<Result> VlmClient::poll(int max_wait_ms) { return impl_->poll(max_wait_ms); }

void VlmClient::run_until_done(const std::function<void(Result&&)>& on_result) {
  while (pending() > 0)
    for (Result& r : poll(250)) on_result(std::move(r));
}

std::vector<Result> VlmClient::run_all(std::vector<Request> requests) {
  if (pending() != 0)
    throw std::logic_error("vlm client: run_all needs an idle client (requests are pending)");
  std::unordered_map<Ticket, size_t> slot;
  for (size_t i = 0; i < requests.size(); ++i) slot.emplace(submit(std::move(requests[i])), i);
  std::vector<Result> results(requests.size());
  run_until_done([&](Result&& r) { results[slot.at(r.ticket)] = std::move(r); });
  return results;
}

size_t VlmClient::pending() const { return impl_->pending; }

const std::string& VlmClient::gave_up() const { return impl_->gave_up; }

std::optional<double> VlmClient::failing_for_s() const {
  const auto since = impl_->pool.all_failing_until(0);
  if (!since) return std::nullopt;
  return seconds_between(*since, Clock::now());
}

std::vector<EndpointStats> VlmClient::endpoint_stats() const {
  std::vector<EndpointStats> out;
  for (const auto& e : impl_->pool.endpoints())
    out.push_back({e.display, e.attempts, e.failures, e.in_flight});
  return out;
}

std::vector<PrefixCounts> VlmClient::prefix_counts() const {
  std::vector<PrefixCounts> out;
  const auto& endpoints = impl_->pool.endpoints();
  for (size_t i = 0; i < endpoints.size(); ++i)
    out.push_back({endpoints[i].display, impl_->affinity.requests()[i], impl_->affinity.prefills()[i]});
  return out;
}

const ClientConfig& VlmClient::config() const { return impl_->config; }

}  // namespace covlm::vlm
