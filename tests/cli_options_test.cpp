// Help texts and the checks behind them come from one table: every numeric option a command's
// help shows with a range and a default must accept that default.
#include <gtest/gtest.h>

#include <regex>
#include <string>

#include "cli/client_options.h"
#include "tests/fixtures.h"

namespace covlm {
namespace {

TEST(CliOptions, EveryClientOptionDefaultIsInItsRange) {
  const vlm::ClientConfig c;
  for (const cli::NumberRow& r : cli::client_number_rows()) {
    const double v = std::visit([&](auto field) { return static_cast<double>(c.*field); }, r.field);
    EXPECT_GE(v, r.lo) << r.name;
    EXPECT_LE(v, r.hi) << r.name;
  }
}

TEST(CliOptions, EveryHelpShowsADefaultItsCheckAccepts) {
  const std::regex ranged(R"((--[a-z0-9-]+) [A-Z:]*NUMBER in \[([-0-9.e+]+), ([-0-9.e+]+)\]=([^ \n]+))");
  int checked = 0;
  for (const char* command :
       {"build", "drafts export-batch", "eval run", "synth", "inspect", "export", "eval baselines", "review sheets",
        "audit sample"}) {
    int code = 0;
    const std::string help = testing::run_covlm(std::string(command) + " --help", &code);
    EXPECT_EQ(code, 0) << command << "\n" << help;
    for (std::sregex_iterator it(help.begin(), help.end(), ranged), end; it != end; ++it) {
      const double lo = std::stod((*it)[2]), hi = std::stod((*it)[3]);
      char* stop = nullptr;
      const std::string shown = (*it)[4];
      const double v = std::strtod(shown.c_str(), &stop);
      if (stop == shown.c_str()) continue;  // a non-numeric default ("") is the option's business
      EXPECT_TRUE(v >= lo && v <= hi) << command << ": " << (*it)[0];
      ++checked;
    }
  }
  EXPECT_GT(checked, 20);
}

// The options that shape requests are refused with their reason before anything is sent.
TEST(CliOptions, ExtraBodyFieldsTheClientCannotHonourAreUsageErrors) {
  int code = 0;
  const std::string out = testing::run_covlm(
      "eval run --release . --task cdqa --model m --out /nonexistent-run --extra-body '{\"stream\": true}'", &code);
  EXPECT_EQ(code, 2) << out;
  EXPECT_NE(out.find("\"stream\": covlm reads one JSON reply per request"), std::string::npos) << out;
}

}  // namespace
}  // namespace covlm
