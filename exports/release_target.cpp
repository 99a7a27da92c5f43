#include "exports/release_target.h"

#include <fcntl.h>

#include <signal.h>
#include <stdio.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <charconv>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <system_error>
#include <vector>

namespace covlm::exports {
namespace fs = std::filesystem;
namespace {

bool process_alive(long pid) {
  if (pid <= 0) return false;
  if (pid == static_cast<long>(::getpid())) return true;
  return ::kill(static_cast<pid_t>(pid), 0) == 0 || errno == EPERM;
}

// The pid in "NAME<tag><pid>", or -1.
long pid_after(const std::string& entry, const std::string& prefix) {
  if (entry.size() <= prefix.size() || entry.compare(0, prefix.size(), prefix) != 0) return -1;
  long pid = -1;
  const char* b = entry.data() + prefix.size();
  const char* e = entry.data() + entry.size();
  const auto r = std::from_chars(b, e, pid);
  return r.ec == std::errc() && r.ptr == e ? pid : -1;
}

bool is_release(const fs::path& dir) {
  std::ifstream in(dir / "manifest.json");
  if (!in) return false;
  const auto j = nlohmann::json::parse(in, nullptr, false);
  return j.is_object() && j.value("format", "") == kReleaseFormat;
}

bool empty_folder(const fs::path& dir) {
  std::error_code ec;
  return fs::is_empty(dir, ec) && !ec;
}

// Restores or removes what dead exports of `out` left beside and inside it.
void clean_leftovers(const fs::path& out) {
  const fs::path parent = out.parent_path().empty() ? fs::path(".") : out.parent_path();
  const std::string name = out.filename().string();
  // Listed first, acted on after: a folder is not changed while it is being read.
  const auto list = [](const fs::path& dir) {
    std::vector<fs::path> v;
    std::error_code ec;
    for (fs::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec)) v.push_back(it->path());
    std::sort(v.begin(), v.end());
    return v;
  };
  const std::vector<fs::path> beside = list(parent);
  for (const char* tag : {".old-", ".partial-"})
    for (const fs::path& p : beside) {
      const long pid = pid_after(p.filename().string(), name + tag);
      if (pid < 0 || process_alive(pid)) continue;
      std::error_code ec;
      if (std::strcmp(tag, ".old-") == 0 && !fs::exists(out, ec)) {
        fs::rename(p, out, ec);  // the fallback was killed between its two renames
        if (!ec) continue;
      }
      fs::remove_all(p, ec);
    }
  std::error_code ec;
  if (fs::is_directory(out, ec))
    for (const fs::path& p : list(out)) {
      const long pid = pid_after(p.filename().string(), ".l1-staging-");
      if (pid >= 0 && !process_alive(pid)) fs::remove_all(p, ec);
    }
}

bool exchange(const fs::path& a, const fs::path& b) {
  const char* force_fallback = std::getenv("COVLM_EXPORT_TEST_NO_EXCHANGE");
  if (force_fallback && std::string(force_fallback) == "1") {
    errno = EINVAL;
    return false;
  }
#ifdef SYS_renameat2
  return ::syscall(SYS_renameat2, AT_FDCWD, a.c_str(), AT_FDCWD, b.c_str(), 2 /* RENAME_EXCHANGE */) == 0;
#else
  errno = ENOSYS;
  return false;
#endif
}

}  // namespace

void export_test_kill_point(const char* point) {
  const char* v = std::getenv("COVLM_EXPORT_TEST_KILL");
  if (v && std::strcmp(v, point) == 0) ::raise(SIGKILL);
}

std::string unsafe_release_path(const std::string& rel) {
  if (rel.empty()) return "an empty path";
  size_t pos = 0;
  while (pos <= rel.size()) {
    size_t end = rel.find('/', pos);
    if (end == std::string::npos) end = rel.size();
    const std::string part = rel.substr(pos, end - pos);
    if (part.empty() || part == "." || part == "..")
      return "path '" + rel + "' has an empty, '.' or '..' component";
    for (const char c : part)
      if (!((c >= '0' && c <= '9') || (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || c == '-' || c == '_' ||
            c == '.'))
        return "path '" + rel + "' has a character outside A-Z a-z 0-9 . _ -";
    pos = end + 1;
  }
  return {};
}

fs::path release_folder(const fs::path& requested) {
  fs::path out = requested.lexically_normal();
  if (!out.empty() && out.filename().empty()) out = out.parent_path();  // "release/"
  if (out.empty() || out == out.root_path() || out.filename() == "." || out.filename() == "..")
    throw std::runtime_error("release folder '" + requested.string() + "': name a folder (not /, . or ..)");
  return out;
}

fs::path staging_folder(const fs::path& out) {
  return out.parent_path() / (out.filename().string() + ".partial-" + std::to_string(::getpid()));
}

ReleaseTarget prepare_release_target(const fs::path& out, bool force) {
  clean_leftovers(out);
  ReleaseTarget t;
  t.out = out;
  std::error_code ec;
  const auto st = fs::symlink_status(out, ec);
  t.exists = fs::exists(st);
  if (t.exists) {
    if (!fs::is_directory(st))
      throw std::runtime_error(out.string() + ": exists and is not a folder; refusing to replace it");
    if (!force) throw std::runtime_error(out.string() + ": exists (pass --force to replace the release)");
    if (!is_release(out) && !empty_folder(out))
      throw std::runtime_error(out.string() + ": not a covlm release (no manifest.json of format " + kReleaseFormat +
                               "); --force replaces releases only");
  }
  t.stage = staging_folder(out);
  return t;
}

void install_release(const ReleaseTarget& t) {
  export_test_kill_point("staged");
  if (!t.exists) {
    fs::rename(t.stage, t.out);
    return;
  }
  if (exchange(t.stage, t.out)) {
    export_test_kill_point("exchanged");
    std::error_code ec;
    fs::remove_all(t.stage, ec);  // the old release; a failure only leaves a leftover the next export removes
    return;
  }
  if (errno != EINVAL && errno != ENOSYS && errno != ENOTSUP)
    throw std::runtime_error(t.out.string() + ": cannot swap in the new release: " + std::strerror(errno));
  const fs::path old = t.out.parent_path() / (t.out.filename().string() + ".old-" + std::to_string(::getpid()));
  fs::remove_all(old);
  fs::rename(t.out, old);
  export_test_kill_point("between-renames");
  try {
    fs::rename(t.stage, t.out);
  } catch (...) {
    fs::rename(old, t.out);
    throw;
  }
  std::error_code ec;
  fs::remove_all(old, ec);
}

void link_release_files(const fs::path& from, const fs::path& to, const std::vector<std::string>& skip) {
  std::error_code ec;
  for (fs::recursive_directory_iterator it(from, fs::directory_options::none, ec), end; !ec && it != end;
       it.increment(ec)) {
    const fs::path rel = fs::relative(it->path(), from);
    const std::string top = rel.begin()->string();
    if (std::find(skip.begin(), skip.end(), top) != skip.end() || top.rfind(".l1-staging-", 0) == 0) {
      if (it->is_directory()) it.disable_recursion_pending();
      continue;
    }
    const auto st = it->symlink_status();
    if (fs::is_directory(st)) {
      fs::create_directories(to / rel);
      continue;
    }
    if (!fs::is_regular_file(st)) continue;
    fs::create_directories((to / rel).parent_path());
    std::error_code le;
    fs::create_hard_link(it->path(), to / rel, le);
    if (le) fs::copy_file(it->path(), to / rel);
  }
  if (ec) throw std::runtime_error(from.string() + ": cannot list the release: " + ec.message());
}

}  // namespace covlm::exports
