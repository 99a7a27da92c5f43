// The README's quick start names items of the sample that scripts/run-sample.sh builds (seed 7,
// four sequences of 120 frames): a reviewer copying its commands must find those items.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <regex>
#include <set>
#include <sstream>
#include <string>

#include "covlm/test_paths.h"
#include "db/review_db.h"
#include "db/work_db.h"
#include "tests/fixtures.h"

namespace covlm {
namespace {
namespace fs = std::filesystem;

TEST(ReadmeQuickStart, ItemIdsExistInTheSampleItBuilds) {
  std::ifstream in(fs::path(COVLM_SOURCE_DIR) / "README.md");
  std::stringstream ss;
  ss << in.rdbuf();
  const std::string readme = ss.str();
  std::set<std::string> ids;
  const std::regex id_re(R"((?:train|val)_\d{6}\.L[234](?:\.[a-z0-9_]+)?)");
  for (auto it = std::sregex_iterator(readme.begin(), readme.end(), id_re); it != std::sregex_iterator(); ++it)
    ids.insert(it->str());
  ASSERT_FALSE(ids.empty()) << "the README's quick start names no item";

  // As run-sample.sh generates it; item ids do not depend on the pictures, so none are drawn.
  synth::SynthOptions o;
  o.seed = 7;
  o.sequences = 4;
  o.frames = 120;
  o.images = synth::ImageMode::None;
  const fs::path work = testing::drafted_work_db("readme-sample", o, "readme-sample");
  db::WorkDb w(work, db::Connection::ReadOnly{});
  for (const auto& id : ids) EXPECT_TRUE(db::item_status(w.conn(), id).has_value()) << id << " is not in the sample";
}

}  // namespace
}  // namespace covlm
