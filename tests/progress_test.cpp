// The progress model of drafting, batch export and eval run (builder/util/progress.h): items
// by outcome, requests apart, and a rate and an ETA only once something was answered.
#include <gtest/gtest.h>

#include <cstdio>
#include <string>

#include "builder/util/progress.h"

namespace covlm {
namespace {

std::string printed(FILE* f) {
  std::fflush(f);
  std::rewind(f);
  std::string s;
  for (int c; (c = std::fgetc(f)) != EOF;) s += static_cast<char>(c);
  return s;
}

TEST(Progress, NothingAnsweredShowsNoRateNorEtaAndWaitingIsNotFailing) {
  FILE* f = std::tmpfile();
  ASSERT_NE(f, nullptr);
  Progress p(f, "drafts", 10, 0);
  p.asked(4);
  for (int i = 0; i < 4; ++i) p.request_ended(3, false);
  p.waiting("L2 not answered", 6);
  p.not_started(4);
  p.finish();
  const std::string out = printed(f);
  std::fclose(f);
  EXPECT_NE(out.find("drafts 0/10 items: 0 passed, 0 failed, 6 waiting (L2 not answered 6), 4 not started; "
                     "requests: 4 asked, 12 attempts, 0 answered"),
            std::string::npos)
      << out;
  EXPECT_EQ(out.find("/s"), std::string::npos) << out;
  EXPECT_EQ(out.find("ETA"), std::string::npos) << out;
  EXPECT_NE(out.find("(stopped)"), std::string::npos) << out;
}

TEST(Progress, RateAndEtaComeFromAnsweredRequestsAndFinishedItems) {
  FILE* f = std::tmpfile();
  ASSERT_NE(f, nullptr);
  Progress p(f, "eval run", 4, 0);
  p.asked(2);
  p.request_ended(1, true);
  p.request_ended(2, true);
  p.passed();
  p.failed("HTTP 413");
  const std::string out = printed(f);
  std::fclose(f);
  EXPECT_NE(out.find("eval run 2/4 items: 1 passed, 1 failed (HTTP 413 1); requests: 2 asked, 3 attempts, 2 answered"),
            std::string::npos)
      << out;
  EXPECT_NE(out.find("answers/s, ETA "), std::string::npos) << out;
}

}  // namespace
}  // namespace covlm
