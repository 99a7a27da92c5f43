// Where a release is written and how it replaces an old one: the one guarded path every export
// (full or partial) takes.
//
// - The folder is refused when it is `/` or `.`/`..`, an existing file, an existing folder
//   without --force, or an existing non-empty folder that is not a covlm release (no
//   manifest.json of this format): --force replaces releases, nothing else.
// - Everything is written into a staging folder `OUT.partial-<pid>` beside OUT; on error it is
//   removed and OUT is untouched.
// - Installing: a new OUT is a rename. An existing OUT is swapped with the staging folder in one
//   renameat2(RENAME_EXCHANGE), so at every instant OUT is the old or the new release; the old
//   one, now in the staging folder, is then removed. Where the filesystem cannot exchange, OUT
//   is renamed to `OUT.old-<pid>` and the staging folder to OUT; a kill between those two
//   renames leaves no OUT, and the next export restores `OUT.old-<pid>` before anything else.
// - Leftovers of dead exports (`OUT.partial-<pid>`, `OUT.old-<pid>` whose process is gone,
//   `.l1-staging-<pid>` inside OUT from older toolkits) are removed at the start of an export.
// - A test hook, the environment variable COVLM_EXPORT_TEST_KILL, read only here, kills the
//   process (SIGKILL) at a named point: `staged` (everything written, nothing installed),
//   `exchanged` (after the exchange, before the old release is removed), `between-renames`
//   (the fallback's window; COVLM_EXPORT_TEST_NO_EXCHANGE=1 forces the fallback).
#pragma once

#include <filesystem>
#include <string>
#include <vector>

namespace covlm::exports {

// The manifest's "format" value; a folder whose manifest.json has it is a release.
inline constexpr const char* kReleaseFormat = "covlm-release-v1";

struct ReleaseTarget {
  std::filesystem::path out;    // normalised, without a trailing separator
  std::filesystem::path stage;  // OUT.partial-<pid>
  bool exists = false;          // OUT exists (and is a release) and will be replaced
};

// `requested` normalised ("release/" is "release"); throws unless it names a folder (not /, .
// or ..). The caller then refuses folders that hold its inputs, before anything is touched.
std::filesystem::path release_folder(const std::filesystem::path& requested);

// OUT.partial-<pid> beside `out`.
std::filesystem::path staging_folder(const std::filesystem::path& out);

// For a folder from release_folder(): restores or removes leftovers of dead exports, then checks
// `out` against the rules above; throws std::runtime_error naming the folder and the reason.
ReleaseTarget prepare_release_target(const std::filesystem::path& out, bool force);

// Moves the staged release into place (see above). Throws on failure; OUT is then as before.
void install_release(const ReleaseTarget& t);

// Hard-links (or copies, across filesystems) every regular file of `from` into `to`, except
// those under a top-level entry in `skip`; symbolic links are not followed. For a partial
// export, which rewrites a few folders of an existing release and keeps the rest.
void link_release_files(const std::filesystem::path& from, const std::filesystem::path& to,
                        const std::vector<std::string>& skip);

// Why `rel` is not a safe path inside a release ("" when it is): relative, components of
// [A-Za-z0-9._-] only, none empty, "." or "..". Every output path goes through it, so an id that
// slipped through upstream can never place a file outside the release or in a stray folder.
std::string unsafe_release_path(const std::string& rel);

// Calls raise(SIGKILL) when COVLM_EXPORT_TEST_KILL names `point`.
void export_test_kill_point(const char* point);

}  // namespace covlm::exports
