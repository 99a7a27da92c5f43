// One dispatcher for covlm and its command groups: the same help, the same exit codes.
#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "tests/fixtures.h"

namespace covlm {
namespace {

TEST(CliDispatch, EveryGroupListsItsSubcommandsAndExitsTheSameWay) {
  struct Case {
    const char* group;
    std::vector<const char*> names;
  };
  const Case cases[] = {{"", {"synth", "build", "export", "review", "audit", "eval"}},
                        {"eval", {"cdqa", "cp", "baselines"}},
                        {"audit", {"sample", "adjudicate", "report"}}};
  for (const auto& c : cases) {
    const std::string g = c.group;
    int rc = -1;
    const std::string help = testing::run_covlm(g + " --help", &rc);
    EXPECT_EQ(rc, 0) << g;
    for (const char* n : c.names) EXPECT_NE(help.find(n), std::string::npos) << g << " --help lacks " << n;
    const std::string none = testing::run_covlm(g, &rc);
    EXPECT_EQ(rc, 2) << "'covlm " << g << "' without a sub-command";
    const std::string bad = testing::run_covlm(g + " no-such-thing", &rc);
    EXPECT_EQ(rc, 2) << g;
    EXPECT_NE(bad.find("unknown"), std::string::npos) << bad;
    EXPECT_NE(bad.find(c.names.back()), std::string::npos) << "the error lists the choices: " << bad;
  }
  // review without a sub-command is the window, whose own options come first in its help.
  int rc = -1;
  const std::string review = testing::run_covlm("review --help", &rc);
  EXPECT_EQ(rc, 0);
  EXPECT_NE(review.find("--reviewer"), std::string::npos) << review;
  EXPECT_NE(review.find("export-decisions"), std::string::npos) << review;
}

TEST(CliDispatch, AnUnknownLayerIsAUsageError) {
  int rc = -1;
  const std::string out = testing::run_covlm("build --work /nonexistent/w.db --stages drafts --drafter offline --layers L2,L9", &rc);
  EXPECT_EQ(rc, 2) << out;
  EXPECT_NE(out.find("'L9' is not a drafted layer"), std::string::npos) << out;
}

}  // namespace
}  // namespace covlm
