// Hostile conditions around the work database and the release: ids that would make paths
// outside the release, partial exports and their guards, exports killed at every install step,
// concurrent builds of one database, a damaged database, bad command-line numbers.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <vector>

#include "builder/build.h"
#include "builder/util/sha256.h"
#include "covlm/test_paths.h"
#include "db/work_db.h"
#include "db/writer_lock.h"
#include "exports/release.h"
#include "tests/fixtures.h"

namespace covlm {
namespace {
namespace fs = std::filesystem;
using json = nlohmann::json;

synth::SynthOptions tree_options() {
  synth::SynthOptions o;
  o.seed = 16;
  o.sequences = 2;
  o.frames = 50;
  // The release draws its annotated views from the key frames' images.
  o.images = synth::ImageMode::KeyFrames;
  o.width = 640;
  o.height = 360;
  o.actors_min = 6;
  o.actors_max = 10;
  return o;
}

fs::path spd_root() { return testing::generated_tree("hostile-release", tree_options()) / "V2X-Seq-SPD"; }

fs::path drafted(const std::string& name) { return testing::drafted_work_db("hostile-release", tree_options(), name); }

struct CliRun {
  int rc = -1;
  int signal = 0;
  std::string out;
};

// Runs the covlm binary with `env` (NAME=value ...) before it; output is stdout and stderr.
CliRun covlm(const std::string& args, const std::string& env = "") {
  const std::string cmd = env + (env.empty() ? "" : " ") + "'" + COVLM_BINARY + "' " + args + " 2>&1";
  FILE* p = popen(cmd.c_str(), "r");
  CliRun r;
  char buf[4096];
  while (size_t n = fread(buf, 1, sizeof buf, p)) r.out.append(buf, n);
  const int st = pclose(p);
  if (WIFEXITED(st)) {
    r.rc = WEXITSTATUS(st);
    // sh reports a child killed by a signal as 128 + the signal.
    if (r.rc > 128) r.signal = r.rc - 128;
  } else if (WIFSIGNALED(st)) {
    r.signal = WTERMSIG(st);  // sh exec'd the command itself
  }
  return r;
}

std::string q(const fs::path& p) { return "'" + p.string() + "'"; }

std::string slurp(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

std::map<std::string, std::string> tree_bytes(const fs::path& root) {
  std::map<std::string, std::string> out;
  for (const auto& e : fs::recursive_directory_iterator(root))
    if (e.is_regular_file()) out[fs::relative(e.path(), root).generic_string()] = slurp(e.path());
  return out;
}

std::vector<std::string> entries(const fs::path& dir) {
  std::vector<std::string> v;
  for (const auto& e : fs::directory_iterator(dir)) v.push_back(e.path().filename().string());
  std::sort(v.begin(), v.end());
  return v;
}

// The manifest lists exactly the files there, with their hashes.
void expect_manifest_matches(const fs::path& release) {
  const json m = json::parse(slurp(release / "manifest.json"));
  std::map<std::string, std::string> listed;
  for (const auto& f : m["files"]) listed[f["path"]] = f["sha256"];
  std::map<std::string, std::string> there;
  for (const auto& [rel, bytes] : tree_bytes(release))
    if (rel != "manifest.json") there[rel] = sha256_hex(bytes);
  EXPECT_EQ(listed, there);
}

exports::ReleaseOptions release_options(const fs::path& db, const fs::path& out) {
  exports::ReleaseOptions o;
  o.work_db = db;
  o.out = out;
  o.include_pending = true;
  return o;
}

TEST(HostileRelease, AnIdThatWouldLeaveTheReleaseIsRefused) {
  const fs::path db = drafted("hostile-escape");
  {
    db::WorkDb w(db);
    FrameRecord f = w.frames().front();
    for (const std::string id : {"train_0/../../../../x", "train_00/004"}) {
      f.sample_id = id;
      f.vehicle_frame = id.substr(6);
      db::Statement s(w.conn(), "INSERT INTO frames(sample_id, split, sequence_id, vehicle_frame, infra_frame, "
                                "roadside_present, vehicle_ts, infra_ts, ego_image, infra_image, complete_horizon) "
                                "VALUES(?, 'train', ?, ?, '', 0, 1, 0, '', '', 0)");
      s.bind(1, f.sample_id).bind(2, f.sequence_id).bind(3, f.vehicle_frame).run();
    }
  }
  const fs::path dir = testing::temp_dir("hostile-escape-out");
  for (const bool l1_only : {false, true}) {
    exports::ReleaseOptions o = release_options(db, dir / "release");
    if (l1_only) o.layers = {"L1"};
    try {
      exports::write_release(o);
      ADD_FAILURE() << "exported an escaping id";
    } catch (const std::runtime_error& e) {
      EXPECT_NE(std::string(e.what()).find("refusing to write"), std::string::npos) << e.what();
    }
    EXPECT_TRUE(entries(dir).empty());
    EXPECT_FALSE(fs::exists(dir.parent_path().parent_path() / "x.json"));
  }
}

TEST(HostileRelease, APartialExportTakesEveryGuardAndUpdatesTheManifest) {
  const fs::path db = drafted("hostile-partial");
  const fs::path dir = testing::temp_dir("hostile-partial-out");
  const fs::path rel = dir / "release";
  exports::write_release(release_options(db, rel));
  const auto before = tree_bytes(rel);

  // Without --force an existing release is refused, and nothing changes.
  exports::ReleaseOptions l1 = release_options(db, rel);
  l1.layers = {"L1"};
  EXPECT_THROW(exports::write_release(l1), std::runtime_error);
  EXPECT_EQ(tree_bytes(rel), before);

  // Never into the source tree, a file, /, or a folder that is not a release.
  exports::ReleaseOptions bad = l1;
  bad.force = true;
  for (const fs::path& out : {spd_root() / "release", spd_root(), fs::path("/")}) {
    bad.out = out;
    EXPECT_THROW(exports::write_release(bad), std::runtime_error) << out;
  }
  std::ofstream(dir / "plain-file") << "x";
  bad.out = dir / "plain-file";
  EXPECT_THROW(exports::write_release(bad), std::runtime_error);
  EXPECT_EQ(slurp(dir / "plain-file"), "x");
  fs::create_directories(dir / "not-a-release");
  std::ofstream(dir / "not-a-release" / "notes.txt") << "mine";
  bad.out = dir / "not-a-release";
  EXPECT_THROW(exports::write_release(bad), std::runtime_error);
  EXPECT_EQ(slurp(dir / "not-a-release" / "notes.txt"), "mine");

  // With --force: the L1 folders are rewritten, every other file kept, the manifest lists what
  // is there and records the partial export.
  l1.force = true;
  const exports::ReleaseReport r = exports::write_release(l1);
  EXPECT_GT(r.frames, 0);
  const auto after = tree_bytes(rel);
  EXPECT_EQ(after.size(), before.size());
  for (const auto& [path, bytes] : before) {
    if (path == "manifest.json") continue;
    EXPECT_EQ(after.at(path), bytes) << path;
  }
  expect_manifest_matches(rel);
  const json m = json::parse(slurp(rel / "manifest.json"));
  ASSERT_EQ(m["partial_exports"].size(), 1u);
  EXPECT_EQ(m["partial_exports"][0]["layers"], json::array({"L1"}));
  EXPECT_EQ(m["format"], "covlm-release-v1");
  EXPECT_EQ(entries(dir), (std::vector<std::string>{"not-a-release", "plain-file", "release"}));

  // Into a new folder: a release of the L1 files with its own manifest.
  exports::ReleaseOptions fresh = release_options(db, dir / "l1-only");
  fresh.layers = {"L1"};
  exports::write_release(fresh);
  expect_manifest_matches(dir / "l1-only");
  EXPECT_EQ(entries(dir / "l1-only"), (std::vector<std::string>{"l1_motion_refined", "l1_perception", "manifest.json"}));
}

TEST(HostileRelease, KilledExportsLeaveTheReleaseWholeAndTheirLeftoversAreRemoved) {
  const fs::path db = drafted("hostile-kill");
  const fs::path dir = testing::temp_dir("hostile-kill-out");
  const fs::path rel = dir / "R";
  const std::string args = "export --work " + q(db) + " --out " + q(rel) + " --include-pending";

  // Killed with everything staged: no R, a visible R.partial-<pid> ...
  CliRun k = covlm(args, "COVLM_EXPORT_TEST_KILL=staged");
  EXPECT_EQ(k.signal, SIGKILL) << k.out;
  EXPECT_FALSE(fs::exists(rel));
  ASSERT_EQ(entries(dir).size(), 1u);
  EXPECT_EQ(entries(dir)[0].rfind("R.partial-", 0), 0u);
  // ... which the next export removes.
  CliRun ok = covlm(args);
  ASSERT_EQ(ok.rc, 0) << ok.out;
  EXPECT_EQ(entries(dir), std::vector<std::string>{"R"});
  const auto first = tree_bytes(rel);

  // --force killed right after the exchange: R is the new release (identical bytes here).
  k = covlm(args + " --force", "COVLM_EXPORT_TEST_KILL=exchanged");
  EXPECT_EQ(k.signal, SIGKILL) << k.out;
  EXPECT_EQ(tree_bytes(rel), first);
  ok = covlm(args + " --force");
  ASSERT_EQ(ok.rc, 0) << ok.out;
  EXPECT_EQ(entries(dir), std::vector<std::string>{"R"});

  // The fallback without an exchange, killed between its two renames: no R for a moment; the
  // next export (even one that then refuses, without --force) restores it first.
  k = covlm(args + " --force", "COVLM_EXPORT_TEST_NO_EXCHANGE=1 COVLM_EXPORT_TEST_KILL=between-renames");
  EXPECT_EQ(k.signal, SIGKILL) << k.out;
  EXPECT_FALSE(fs::exists(rel));
  CliRun refused = covlm(args);
  EXPECT_EQ(refused.rc, 1) << refused.out;
  EXPECT_NE(refused.out.find("exists"), std::string::npos) << refused.out;
  EXPECT_EQ(tree_bytes(rel), first);
  EXPECT_EQ(entries(dir), std::vector<std::string>{"R"});

  // The fallback, not killed, replaces the release.
  ok = covlm(args + " --force", "COVLM_EXPORT_TEST_NO_EXCHANGE=1");
  ASSERT_EQ(ok.rc, 0) << ok.out;
  EXPECT_EQ(tree_bytes(rel), first);
  EXPECT_EQ(entries(dir), std::vector<std::string>{"R"});
}

// Every row of the rule layers and the provenance, in a fixed order, as text.
std::string dump_rule_layers(const fs::path& path) {
  db::WorkDb w(path);
  std::string out;
  for (const char* sql : {"SELECT * FROM frames ORDER BY sample_id", "SELECT * FROM objects ORDER BY sample_id, object_index",
                          "SELECT * FROM plans ORDER BY sample_id", "SELECT * FROM catalog ORDER BY sample_id, position",
                          "SELECT * FROM cdqa_items ORDER BY sample_id, position",
                          "SELECT * FROM eval_bundles ORDER BY sample_id, position",
                          "SELECT * FROM stage_progress ORDER BY stage, sequence_id",
                          "SELECT key, value FROM meta WHERE key <> 'spd_root' ORDER BY key"}) {
    db::Statement s(w.conn(), sql);
    out += std::string(sql) + "\n";
    while (s.step()) {
      for (int c = 0; c < s.column_count(); ++c) out += s.text(c) + "|";
      out += "\n";
    }
  }
  return out;
}

TEST(HostileRelease, ConcurrentBuildsOfOneDatabaseEqualASerialBuild) {
  const fs::path dir = testing::temp_dir("hostile-concurrent");
  const std::string spd = q(spd_root());
  CliRun serial = covlm("build --spd " + spd + " --work " + q(dir / "serial.db") + " --threads 1");
  ASSERT_EQ(serial.rc, 0) << serial.out;
  const std::string expected = dump_rule_layers(dir / "serial.db");
  ASSERT_NE(expected.find("catalog"), std::string::npos);

  constexpr int kBuilds = 3, kTrials = 4;
  for (int trial = 0; trial < kTrials; ++trial) {
    SCOPED_TRACE("trial " + std::to_string(trial));
    const fs::path db = dir / ("trial-" + std::to_string(trial) + ".db");
    std::vector<FILE*> pipes;
    for (int b = 0; b < kBuilds; ++b) {
      const std::string cmd = std::string("'") + COVLM_BINARY + "' build --wait --threads 1 --spd " + spd +
                              " --work " + q(db) + " 2>&1";
      pipes.push_back(popen(cmd.c_str(), "r"));
    }
    for (FILE* p : pipes) {
      std::string out;
      char buf[4096];
      while (size_t n = fread(buf, 1, sizeof buf, p)) out.append(buf, n);
      const int st = pclose(p);
      EXPECT_TRUE(WIFEXITED(st) && WEXITSTATUS(st) == 0) << out;
    }
    EXPECT_EQ(dump_rule_layers(db), expected);
  }

  // Without --wait, a second build refuses while one holds the database.
  const fs::path db = dir / "held.db";
  const db::WriterLock held(db, false);
  CliRun refused = covlm("build --spd " + spd + " --work " + q(db));
  EXPECT_EQ(refused.rc, 1) << refused.out;
  EXPECT_NE(refused.out.find("another covlm build (pid " + std::to_string(::getpid()) + ")"), std::string::npos)
      << refused.out;
  EXPECT_NE(refused.out.find("--wait"), std::string::npos) << refused.out;
  EXPECT_FALSE(fs::exists(db));
}

TEST(HostileRelease, ADamagedDatabaseIsNamedBeforeAnythingIsWritten) {
  const fs::path dir = testing::temp_dir("hostile-corrupt");
  const fs::path db = dir / "work.db";
  CliRun built = covlm("build --spd " + q(spd_root()) + " --work " + q(db));
  ASSERT_EQ(built.rc, 0) << built.out;
  ASSERT_FALSE(fs::exists(dir / "work.db-wal"));  // checkpointed on close
  // Garbage over every page but the first (the header and schema stay readable).
  {
    std::fstream f(db, std::ios::in | std::ios::out | std::ios::binary);
    const auto size = static_cast<std::streamoff>(fs::file_size(db));
    const std::streamoff page = 4096;
    ASSERT_GT(size, 3 * page);
    std::string junk(static_cast<size_t>(size - 2 * page), '\x5a');
    f.seekp(2 * page);
    f.write(junk.data(), static_cast<std::streamsize>(junk.size()));
  }
  CliRun r = covlm("build --spd " + q(spd_root()) + " --work " + q(db));
  EXPECT_EQ(r.rc, 1) << r.out;
  EXPECT_NE(r.out.find(db.string()), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("corrupt"), std::string::npos) << r.out;
  // Another command on the damaged file also names it.
  CliRun s = covlm("stats --work " + q(db));
  EXPECT_NE(s.rc, 0) << s.out;
  EXPECT_NE(s.out.find(db.string()), std::string::npos) << s.out;
}

TEST(HostileRelease, UsageErrorsAndBadNumbersExitTwo) {
  const std::string spd = q(spd_root());
  const fs::path dir = testing::temp_dir("hostile-usage");
  const std::string db = q(dir / "work.db");
  for (const std::string& args : std::vector<std::string>{
           "inspect --spd " + spd + " --rotation-tolerance nan",
           "inspect --spd " + spd + " --rotation-tolerance inf",
           "inspect --spd " + spd + " --rotation-tolerance -1",
           "inspect --spd " + spd + " --threads -5",
           "inspect --spd " + spd + " --threads 1.5",
           "inspect",
           "build --spd " + spd + " --work " + db + " --threads -5",
           "build --spd " + spd + " --work " + db + " --threads nan",
           "build --spd " + spd,
           "build --spd " + spd + " --work " + db + " --stages drafts",
           "build --spd " + spd + " --work " + db + " --drafter offline --timeout nan",
           "build --spd " + spd + " --work " + db + " --no-such-option",
           "export --work " + db + " --out " + q(dir / "r") + " --layers L2",
           "synth --out " + q(dir / "s") + " --seed 1 --sequences 0",
           "synth --out " + q(dir / "s") + " --seed 1 --ego-speed nan",
           "stats",
       }) {
    const CliRun r = covlm(args);
    EXPECT_EQ(r.rc, 2) << args << "\n" << r.out;
  }
  EXPECT_FALSE(fs::exists(dir / "work.db"));
  EXPECT_EQ(covlm("build --help").rc, 0);
}

}  // namespace
}  // namespace covlm
