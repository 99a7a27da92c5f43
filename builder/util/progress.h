// Progress of a long stage: on a terminal one line rewritten in place (done/total, rate, ETA,
// failures); otherwise a plain line every few seconds, so logs stay readable; a summary at the
// end either way.
#pragma once

#include <chrono>
#include <cstdint>
#include <cstdio>
#include <string>

namespace covlm {

class Progress {
 public:
  // `out` may be null (silent). `interactive` defaults to whether `out` is a terminal.
  Progress(FILE* out, std::string what, int64_t total, double plain_interval_s = 10.0);
  void set_total(int64_t total) { total_ = total; }
  void add(int64_t done, int64_t failed = 0);  // reports when due
  void note(const std::string& line);          // a line of its own, above the progress line
  void set_status(std::string status) { status_ = std::move(status); }  // shown after the counts ("" none)
  void finish();                               // the summary line
  int64_t done() const { return done_; }
  int64_t failed() const { return failed_; }
  bool interactive() const { return interactive_; }

 private:
  std::string line() const;
  FILE* out_;
  std::string what_, status_;
  int64_t total_, done_ = 0, failed_ = 0;
  double interval_s_;
  bool interactive_ = false;
  bool finished_ = false;
  std::chrono::steady_clock::time_point start_, last_;
};

}  // namespace covlm
