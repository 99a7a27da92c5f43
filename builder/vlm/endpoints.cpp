#include "builder/vlm/endpoints.h"

#include <algorithm>
#include <limits>
#include <stdexcept>

namespace covlm::vlm {

std::string chat_completions_url(const std::string& base_url) {
  if (base_url.rfind("http://", 0) != 0 && base_url.rfind("https://", 0) != 0)
    throw std::invalid_argument("vlm endpoint '" + without_credentials(base_url) +
                                "': expected an http:// or https:// base URL");
  std::string base = base_url;
  while (!base.empty() && base.back() == '/') base.pop_back();
  const std::string v1 = "/v1";
  if (base.size() >= v1.size() && base.compare(base.size() - v1.size(), v1.size(), v1) == 0)
    return base + "/chat/completions";
  return base + "/v1/chat/completions";
}

std::string without_credentials(const std::string& url) {
  const size_t scheme = url.find("://");
  if (scheme == std::string::npos) return url;
  const size_t host_start = scheme + 3;
  const size_t path_start = url.find('/', host_start);
  const size_t at = url.rfind('@', path_start == std::string::npos ? url.size() : path_start);
  if (at == std::string::npos || at < host_start) return url;
  return url.substr(0, host_start) + url.substr(at + 1);
}

EndpointPool::EndpointPool(const std::vector<std::string>& base_urls, int max_in_flight_each)
    : max_in_flight_each_(max_in_flight_each) {
  if (base_urls.empty()) throw std::invalid_argument("vlm client: no endpoint base URLs");
  const Clock::time_point created = Clock::now();
  for (const auto& base : base_urls) {
    Endpoint e;
    e.healthy_at = created;
    e.base_url = base;
    e.url = chat_completions_url(base);
    e.display = without_credentials(base);
    endpoints_.push_back(std::move(e));
  }
}

int EndpointPool::capacity(const Endpoint& e, Clock::time_point now) const {
  if (e.stopped || now < e.cooldown_until) return 0;
  // On probation one request tests the endpoint before it gets its full share again.
  const int cap = e.consecutive_failures > 0 ? 1 : max_in_flight_each_;
  return cap - e.in_flight;
}

namespace {
int fails_at(const std::vector<uint16_t>& failures_here, size_t i) {
  return failures_here.empty() ? 0 : int{failures_here[i]};
}
}  // namespace

int EndpointPool::fewest_failures(const std::vector<uint16_t>& failures_here, Clock::time_point now) const {
  int fewest = std::numeric_limits<int>::max();
  for (size_t i = 0; i < endpoints_.size(); ++i)
    if (!endpoints_[i].stopped && now >= endpoints_[i].cooldown_until)
      fewest = std::min(fewest, fails_at(failures_here, i));
  return fewest;
}

bool EndpointPool::can_take(int i, const std::vector<uint16_t>& failures_here, Clock::time_point now) const {
  if (i < 0 || static_cast<size_t>(i) >= endpoints_.size()) return false;
  const Endpoint& e = endpoints_[static_cast<size_t>(i)];
  return e.consecutive_failures == 0 && capacity(e, now) > 0 &&
         fails_at(failures_here, static_cast<size_t>(i)) == fewest_failures(failures_here, now);
}

int EndpointPool::pick(const std::vector<uint16_t>& failures_here, Clock::time_point now) const {
  auto fails = [&](size_t i) { return fails_at(failures_here, i); };
  // Among endpoints not cooling down, the fewest failures of this request...
  const int fewest = fewest_failures(failures_here, now);
  // ...then the fewest in flight, then list order.
  int best = -1;
  for (size_t i = 0; i < endpoints_.size(); ++i) {
    const Endpoint& e = endpoints_[i];
    if (fails(i) != fewest || capacity(e, now) <= 0) continue;
    if (best < 0 || e.in_flight < endpoints_[static_cast<size_t>(best)].in_flight)
      best = static_cast<int>(i);
  }
  return best;
}

std::optional<Clock::time_point> EndpointPool::next_cooldown_end(Clock::time_point now) const {
  std::optional<Clock::time_point> next;
  for (const auto& e : endpoints_)
    if (e.cooldown_until > now && (!next || e.cooldown_until < *next)) next = e.cooldown_until;
  return next;
}

void EndpointPool::started(int i) {
  Endpoint& e = endpoints_[static_cast<size_t>(i)];
  // Failing "since its last success" counts from its first attempt, not from before the run
  // had anything to send (images still being encoded).
  if (e.attempts == 0) e.healthy_at = Clock::now();
  ++e.in_flight;
  ++e.attempts;
}

void EndpointPool::succeeded(int i) {
  Endpoint& e = endpoints_[static_cast<size_t>(i)];
  --e.in_flight;
  e.consecutive_failures = 0;
  e.healthy_at = Clock::now();
}

void EndpointPool::failed(int i, Clock::time_point now, double cooldown_s, std::string error) {
  Endpoint& e = endpoints_[static_cast<size_t>(i)];
  e.last_error = std::move(error);
  --e.in_flight;
  ++e.consecutive_failures;
  ++e.failures;
  const auto until =
      now + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(cooldown_s));
  if (until > e.cooldown_until) e.cooldown_until = until;
}

std::optional<Clock::time_point> EndpointPool::all_failing_until(double seconds) const {
  Clock::time_point latest{};
  for (const auto& e : endpoints_) {
    if (e.stopped) continue;  // failing for good
    if (e.consecutive_failures == 0) return std::nullopt;
    latest = std::max(latest, e.healthy_at);
  }
  return latest + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(seconds));
}

std::string EndpointPool::last_errors() const {
  std::string s;
  for (const auto& e : endpoints_)
    s += (s.empty() ? "" : "; ") + (e.last_error.empty() ? e.display + ": no error" : e.last_error);
  return s;
}

void EndpointPool::stop(int i, std::string error) {
  Endpoint& e = endpoints_[static_cast<size_t>(i)];
  --e.in_flight;
  e.stopped = true;
  e.last_error = std::move(error);
}

bool EndpointPool::all_stopped() const {
  return std::all_of(endpoints_.begin(), endpoints_.end(), [](const Endpoint& e) { return e.stopped; });
}

void EndpointPool::finished_without_verdict(int i) {
  --endpoints_[static_cast<size_t>(i)].in_flight;
}

}  // namespace covlm::vlm
