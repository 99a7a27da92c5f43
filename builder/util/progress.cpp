#include "builder/util/progress.h"

#include <unistd.h>

namespace covlm {
namespace {
double seconds(std::chrono::steady_clock::duration d) { return std::chrono::duration<double>(d).count(); }

std::string clock_text(double s) {
  char b[32];
  const auto t = static_cast<long>(s + 0.5);
  if (t >= 3600) std::snprintf(b, sizeof b, "%ldh%02ldm", t / 3600, (t / 60) % 60);
  else std::snprintf(b, sizeof b, "%ldm%02lds", t / 60, t % 60);
  return b;
}

int64_t sum(const std::map<std::string, int64_t>& m) {
  int64_t n = 0;
  for (const auto& [k, v] : m) n += v;
  return n;
}

// "2 failed (checks 1, HTTP 413 1)"
std::string by_reason(const char* what, const std::map<std::string, int64_t>& m) {
  std::string s = std::to_string(sum(m)) + " " + what;
  if (m.empty()) return s;
  std::string inner;
  for (const auto& [k, v] : m) inner += (inner.empty() ? "" : ", ") + k + " " + std::to_string(v);
  return s + " (" + inner + ")";
}
}  // namespace

int64_t ProgressCounts::failed_total() const { return sum(failed); }
int64_t ProgressCounts::waiting_total() const { return sum(waiting); }

Progress::Progress(FILE* out, std::string what, int64_t total, double plain_interval_s)
    : out_(out), what_(std::move(what)), interval_s_(plain_interval_s) {
  c_.total = total;
  interactive_ = out_ && isatty(fileno(out_));
  start_ = last_ = std::chrono::steady_clock::now();
}

void Progress::passed(int64_t n) {
  c_.passed += n;
  tick();
}
void Progress::failed(const std::string& reason, int64_t n) {
  if (n > 0) c_.failed[reason] += n;
  tick();
}
void Progress::waiting(const std::string& reason, int64_t n) {
  if (n > 0) c_.waiting[reason] += n;
  tick();
}
void Progress::not_started(int64_t n) {
  c_.not_started += n;
  tick();
}
void Progress::asked(int64_t n) { c_.asked += n; }
void Progress::request_ended(int attempts, bool answered) {
  c_.attempts += attempts;
  c_.answered += answered ? 1 : 0;
}

std::string Progress::summary() const {
  std::string s = std::to_string(c_.finished()) + "/" + std::to_string(c_.total) + " items: " +
                  std::to_string(c_.passed) + " passed, " + by_reason("failed", c_.failed);
  if (!c_.waiting.empty()) s += ", " + by_reason("waiting", c_.waiting);
  if (c_.not_started > 0) s += ", " + std::to_string(c_.not_started) + " not started";
  s += "; requests: " + std::to_string(c_.asked) + " asked, " + std::to_string(c_.attempts) + " attempt" +
       (c_.attempts == 1 ? "" : "s") + ", " + std::to_string(c_.answered) + " answered";
  return s;
}

std::string Progress::line(bool final) const {
  const double el = seconds(std::chrono::steady_clock::now() - start_);
  std::string s = what_ + " " + summary() + "; elapsed " + clock_text(el);
  // Only answered requests make a rate: items replayed or refused at once say nothing of the
  // server's pace.
  if (c_.answered > 0 && el > 0) {
    char b[64];
    std::snprintf(b, sizeof b, ", %.1f answers/s", static_cast<double>(c_.answered) / el);
    s += b;
    const int64_t left = c_.total - c_.finished() - c_.waiting_total() - c_.not_started;
    if (!final && c_.finished() > 0 && left > 0)
      s += ", ETA " + clock_text(el * static_cast<double>(left) / static_cast<double>(c_.finished()));
  }
  if (!status_.empty()) s += "; " + status_;
  return s;
}

void Progress::tick() {
  if (!out_) return;
  const auto now = std::chrono::steady_clock::now();
  const double since = seconds(now - last_);
  if (interactive_ ? since < 0.2 : since < interval_s_) return;
  last_ = now;
  if (interactive_) std::fprintf(out_, "\r\033[K%s", line(false).c_str());
  else std::fprintf(out_, "%s\n", line(false).c_str());
  std::fflush(out_);
}

void Progress::note(const std::string& text) {
  if (!out_) return;
  if (interactive_) std::fprintf(out_, "\r\033[K%s\n%s", text.c_str(), line(false).c_str());
  else std::fprintf(out_, "%s\n", text.c_str());
  std::fflush(out_);
}

void Progress::finish() {
  if (!out_ || finished_) return;
  finished_ = true;
  const bool complete = c_.finished() == c_.total && c_.waiting_total() == 0 && c_.not_started == 0;
  std::fprintf(out_, "%s%s (%s)\n", interactive_ ? "\r\033[K" : "", line(true).c_str(), complete ? "done" : "stopped");
  std::fflush(out_);
}

}  // namespace covlm
