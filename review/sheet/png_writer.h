// Rendered sheets written to PNG on worker threads while the renderer draws the next one.
// Encoding a 1600x900 sheet (zlib) costs more CPU than rendering it on llvmpipe, so a sheets run
// that does both in one thread gets half the throughput it could.
#pragma once

#include <condition_variable>
#include <cstdint>
#include <deque>
#include <filesystem>
#include <mutex>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include <opencv2/core.hpp>

namespace covlm::review {

class SheetPngWriter {
 public:
  // `max_queued` sheets may wait (about 4 MB each); write() blocks beyond that.
  explicit SheetPngWriter(int threads = 1, size_t max_queued = 4);
  ~SheetPngWriter();  // waits for the queued sheets; an error not yet reported is dropped
  SheetPngWriter(const SheetPngWriter&) = delete;
  SheetPngWriter& operator=(const SheetPngWriter&) = delete;

  // Queues `sheet` (kept alive by its reference count; OffscreenRenderer never draws into a
  // sheet still held) for `path`. Throws the first failed write's error, if there was one.
  void write(cv::Mat sheet, std::filesystem::path path);
  // Waits until every queued sheet is written; throws std::runtime_error naming the first path
  // that could not be written.
  void finish();
  uint64_t written() const;

 private:
  void work();
  void throw_if_failed();  // with mutex_ held

  mutable std::mutex mutex_;
  std::condition_variable changed_;
  std::deque<std::pair<cv::Mat, std::filesystem::path>> queue_;
  size_t max_queued_;
  size_t busy_ = 0;  // sheets being encoded right now
  uint64_t written_ = 0;
  std::string error_;
  bool stopping_ = false;
  std::vector<std::thread> threads_;
};

}  // namespace covlm::review
