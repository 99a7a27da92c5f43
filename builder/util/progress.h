// Progress of a stage that asks a server about items (drafting, batch export, eval run): one
// model for all of them. Each item ends up counted once, by its outcome - passed, failed (by
// reason), waiting (by reason: it cannot be asked yet) or not started - and requests are
// counted apart: asked (handed to the client or written to a batch file), their HTTP attempts,
// answered. A rate and an ETA are shown only once something was answered and some item is
// finished, so a run against a dead server never shows one. On a terminal one line is
// rewritten in place; otherwise a plain line every few seconds; a summary at the end.
#pragma once

#include <chrono>
#include <cstdint>
#include <cstdio>
#include <map>
#include <string>

namespace covlm {

struct ProgressCounts {
  int64_t total = 0;  // items this run means to finish
  int64_t passed = 0, not_started = 0;
  std::map<std::string, int64_t> failed, waiting;  // by reason
  int64_t asked = 0, attempts = 0, answered = 0;   // requests
  int64_t failed_total() const;
  int64_t waiting_total() const;
  int64_t finished() const { return passed + failed_total(); }
};

class Progress {
 public:
  // `out` may be null (silent).
  Progress(FILE* out, std::string what, int64_t total, double plain_interval_s = 10.0);
  void set_total(int64_t total) { c_.total = total; }

  void passed(int64_t n = 1);
  void failed(const std::string& reason, int64_t n = 1);
  void waiting(const std::string& reason, int64_t n = 1);
  void not_started(int64_t n = 1);
  void asked(int64_t n = 1);
  // A request's end: its HTTP attempts, and whether the server answered it (any HTTP status).
  void request_ended(int attempts, bool answered);

  void tick();                                  // a line when one is due
  void note(const std::string& line);           // a line of its own, above the progress line
  void set_status(std::string status) { status_ = std::move(status); }  // after the counts ("" none)
  void finish();                                // the summary line
  const ProgressCounts& counts() const { return c_; }
  // "12/40 items: 10 passed, 2 failed (checks 2); requests: 14 asked, 14 attempts, 14 answered":
  // the counts in words, without timing (for summaries).
  std::string summary() const;

 private:
  std::string line(bool final) const;
  FILE* out_;
  std::string what_, status_;
  ProgressCounts c_;
  double interval_s_;
  bool interactive_ = false;
  bool finished_ = false;
  std::chrono::steady_clock::time_point start_, last_;
};

}  // namespace covlm
