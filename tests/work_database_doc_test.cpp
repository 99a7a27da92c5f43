// docs/work-database.md against the schema a build creates: every table documented, no table
// documented that does not exist, and the documented schema version is the one in force.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <regex>
#include <set>
#include <sstream>
#include <string>

#include "covlm/test_paths.h"
#include "db/sqlite.h"
#include "db/work_db.h"
#include "tests/fixtures.h"

namespace covlm {
namespace {
namespace fs = std::filesystem;

std::string read_file(const fs::path& p) {
  std::ifstream in(p);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

std::string joined(const std::set<std::string>& s) {
  std::string out;
  for (const auto& x : s) out += (out.empty() ? "" : ", ") + x;
  return out.empty() ? "(none)" : out;
}

TEST(WorkDatabaseDoc, DocumentsExactlyTheTablesAndVersionOfTheSchema) {
  synth::SynthOptions o;
  o.seed = 3;
  o.sequences = 2;
  o.frames = 40;
  o.images = synth::ImageMode::None;
  const fs::path path = testing::drafted_work_db("doc-schema", o, "doc-schema");
  db::WorkDb wdb(path);

  std::set<std::string> actual;
  {
    db::Statement s(wdb.conn(),
                    "SELECT name FROM sqlite_master WHERE type = 'table' AND name NOT LIKE 'sqlite_%'");
    while (s.step()) actual.insert(s.text(0));
  }
  int version = 0;
  {
    db::Statement s(wdb.conn(), "PRAGMA user_version");
    ASSERT_TRUE(s.step());
    version = s.integer(0);
  }

  const std::string doc = read_file(fs::path(COVLM_SOURCE_DIR) / "docs" / "work-database.md");
  ASSERT_FALSE(doc.empty());
  std::set<std::string> documented;
  const std::regex row(R"(^\| `([a-z_0-9]+)` \|)", std::regex::multiline);
  for (auto it = std::sregex_iterator(doc.begin(), doc.end(), row); it != std::sregex_iterator(); ++it)
    documented.insert((*it)[1]);

  std::set<std::string> missing, stale;
  for (const auto& t : actual)
    if (!documented.count(t)) missing.insert(t);
  for (const auto& t : documented)
    if (!actual.count(t)) stale.insert(t);
  EXPECT_TRUE(missing.empty()) << "tables not in docs/work-database.md: " << joined(missing);
  EXPECT_TRUE(stale.empty()) << "documented tables the schema does not have: " << joined(stale);

  std::smatch m;
  ASSERT_TRUE(std::regex_search(doc, m, std::regex(R"(`PRAGMA user_version` \(now (\d+))")))
      << "docs/work-database.md must state the schema version as \"`PRAGMA user_version` (now N\"";
  EXPECT_EQ(std::stoi(m[1]), version);
}

}  // namespace
}  // namespace covlm
