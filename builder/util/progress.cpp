#include "builder/util/progress.h"

#include <unistd.h>

namespace covlm {
namespace {
double seconds(std::chrono::steady_clock::duration d) { return std::chrono::duration<double>(d).count(); }

std::string clock_text(double s) {
  if (s < 0 || s > 1e7) return "--";
  char b[32];
  const auto t = static_cast<long>(s + 0.5);
  if (t >= 3600) std::snprintf(b, sizeof b, "%ldh%02ldm", t / 3600, (t / 60) % 60);
  else std::snprintf(b, sizeof b, "%ldm%02lds", t / 60, t % 60);
  return b;
}
}  // namespace

Progress::Progress(FILE* out, std::string what, int64_t total, double plain_interval_s)
    : out_(out), what_(std::move(what)), total_(total), interval_s_(plain_interval_s) {
  interactive_ = out_ && isatty(fileno(out_));
  start_ = last_ = std::chrono::steady_clock::now();
}

std::string Progress::line() const {
  const double el = seconds(std::chrono::steady_clock::now() - start_);
  const double rate = el > 0 ? static_cast<double>(done_) / el : 0;
  const double eta = rate > 0 ? static_cast<double>(total_ - done_) / rate : -1;
  char b[256];
  std::snprintf(b, sizeof b, "%s %lld/%lld  %.1f/s  elapsed %s  ETA %s  failures %lld", what_.c_str(),
                static_cast<long long>(done_), static_cast<long long>(total_), rate, clock_text(el).c_str(),
                clock_text(eta).c_str(), static_cast<long long>(failed_));
  return status_.empty() ? std::string(b) : std::string(b) + "  " + status_;
}

void Progress::add(int64_t done, int64_t failed) {
  done_ += done;
  failed_ += failed;
  if (!out_) return;
  const auto now = std::chrono::steady_clock::now();
  const double since = seconds(now - last_);
  if (interactive_ ? since < 0.2 : since < interval_s_) return;
  last_ = now;
  if (interactive_) std::fprintf(out_, "\r\033[K%s", line().c_str());
  else std::fprintf(out_, "%s\n", line().c_str());
  std::fflush(out_);
}

void Progress::note(const std::string& text) {
  if (!out_) return;
  if (interactive_) std::fprintf(out_, "\r\033[K%s\n%s", text.c_str(), line().c_str());
  else std::fprintf(out_, "%s\n", text.c_str());
  std::fflush(out_);
}

void Progress::finish() {
  if (!out_ || finished_) return;
  finished_ = true;
  std::fprintf(out_, "%s%s (done)\n", interactive_ ? "\r\033[K" : "", line().c_str());
  std::fflush(out_);
}

}  // namespace covlm
