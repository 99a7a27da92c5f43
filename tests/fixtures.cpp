#include "tests/fixtures.h"

#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <map>
#include <mutex>

#include "covlm/test_paths.h"
#include "builder/build.h"
#include "builder/synth/tree.h"
#include "builder/util/sha256.h"

namespace covlm::testing {
namespace fs = std::filesystem;

namespace {

struct Root {
  fs::path path;
  Root() {
    path = fs::temp_directory_path() / ("covlm-tests-" + std::to_string(::getpid()));
    fs::remove_all(path);
    fs::create_directories(path);
  }
  ~Root() {
    std::error_code ec;
    if (!std::getenv("COVLM_KEEP_TEST_DATA")) fs::remove_all(path, ec);
  }
};

Root& root() {
  static Root r;
  return r;
}

// Two callers that pick the same name with different options get different trees: the cache
// key is the name and the options that change the output.
std::string cache_key(const std::string& key, const synth::SynthOptions& options) {
  return key + "-" + sha256_hex(synth::options_to_json(options).dump()).substr(0, 12);
}

}  // namespace

fs::path temp_dir(const std::string& name) {
  const fs::path p = root().path / name;
  fs::remove_all(p);
  fs::create_directories(p);
  return p;
}

fs::path generated_tree(const std::string& key, const synth::SynthOptions& options) {
  static std::mutex m;
  static std::map<std::string, fs::path> made;
  std::lock_guard<std::mutex> lock(m);
  const std::string k = cache_key(key, options);
  if (auto it = made.find(k); it != made.end()) return it->second;
  const fs::path out = root().path / ("tree-" + k);
  synth::SynthOptions o = options;
  o.force = true;
  synth::generate_tree(o, out);
  made[k] = out;
  return out;
}

fs::path drafted_work_db(const std::string& key, const synth::SynthOptions& options, const std::string& copy_name) {
  static std::mutex m;
  static std::map<std::string, fs::path> built;
  fs::path source;
  {
    std::lock_guard<std::mutex> lock(m);
    const std::string k = cache_key(key, options);
    fs::path& b = built[k];
    if (b.empty()) {
      BuildOptions o;
      o.spd_root = generated_tree(key, options) / "V2X-Seq-SPD";
      o.work_db = temp_dir("drafted-" + k) / "work.db";
      o.stages = {"keyframes", "evidence", "planning", "cdqa", "drafts", "checks"};
      o.drafts.drafter = "offline";
      o.log = nullptr;
      o.drafts.log = nullptr;
      run_build(o);
      b = o.work_db;
    }
    source = b;
  }
  const fs::path out = temp_dir(copy_name) / "work.db";
  fs::copy_file(source, out);
  return out;
}

synth::SynthOptions release_tree_options() {
  synth::SynthOptions o;
  o.seed = 2;
  o.sequences = 3;
  o.frames = 80;
  // rules-v3 labels ("O417 23.4 m", 16 px text) of a busy frame need about this much room.
  o.width = 640;
  o.height = 360;
  o.images = synth::ImageMode::KeyFrames;
  return o;
}

synth::SynthOptions review_tree_options() {
  synth::SynthOptions o;
  o.seed = 23;
  o.sequences = 1;
  o.frames = 40;
  o.width = 640;
  o.height = 384;
  o.images = synth::ImageMode::KeyFrames;
  return o;
}

synth::SynthOptions with_real_conventions(synth::SynthOptions base) {
  base.conventions = synth::Conventions::Real;
  return base;
}

synth::SynthOptions real_tree_options() { return with_real_conventions(release_tree_options()); }

std::string run_covlm(const std::string& args, int* exit_code, const std::string& prefix) {
  const std::string cmd = prefix + "'" + COVLM_BINARY + "' " + args + " 2>&1";
  std::string out;
  FILE* p = ::popen(cmd.c_str(), "r");
  if (p == nullptr) {
    *exit_code = -1;
    return out;
  }
  char buf[4096];
  while (size_t n = fread(buf, 1, sizeof buf, p)) out.append(buf, n);
  const int st = pclose(p);
  *exit_code = WIFEXITED(st) ? WEXITSTATUS(st) : -1;
  return out;
}

}  // namespace covlm::testing
