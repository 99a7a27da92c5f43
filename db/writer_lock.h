// One writer per work database: `covlm build` holds an exclusive lock on DB.lock (beside the
// database) for its whole run, so two builds never interleave their stages. The lock is an
// flock(2) on an open file: the kernel releases it when the process ends, however it ends, so a
// killed build never leaves a stale lock. The file itself stays (removing it would race with a
// process about to lock it) and holds the pid of the last holder, for the message.
#pragma once

#include <filesystem>
#include <string>

namespace covlm::db {

class WriterLock {
 public:
  // Locks `database`'s lock file. With `wait` false, throws std::runtime_error naming the
  // database and the holder's pid when another process holds it; with `wait` true, blocks.
  WriterLock(const std::filesystem::path& database, bool wait);
  ~WriterLock();
  WriterLock(const WriterLock&) = delete;
  WriterLock& operator=(const WriterLock&) = delete;

  static std::filesystem::path lock_path(const std::filesystem::path& database);

 private:
  int fd_ = -1;
};

}  // namespace covlm::db
