#include "review/sheet/png_writer.h"

#include <algorithm>
#include <stdexcept>

#include <opencv2/imgcodecs.hpp>

namespace covlm::review {

SheetPngWriter::SheetPngWriter(int threads, size_t max_queued)
    : max_queued_(std::max<size_t>(max_queued, 1)) {
  const int n = std::max(threads, 1);
  for (int i = 0; i < n; ++i) threads_.emplace_back([this] { work(); });
}

SheetPngWriter::~SheetPngWriter() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    stopping_ = true;  // workers drain the queue before they leave
  }
  changed_.notify_all();
  for (std::thread& t : threads_) t.join();
}

void SheetPngWriter::throw_if_failed() {
  if (!error_.empty()) throw std::runtime_error(error_);
}

void SheetPngWriter::write(cv::Mat sheet, std::filesystem::path path) {
  std::unique_lock<std::mutex> lock(mutex_);
  changed_.wait(lock, [&] { return queue_.size() < max_queued_ || !error_.empty(); });
  throw_if_failed();
  queue_.emplace_back(std::move(sheet), std::move(path));
  lock.unlock();
  changed_.notify_all();
}

void SheetPngWriter::finish() {
  std::unique_lock<std::mutex> lock(mutex_);
  changed_.wait(lock, [&] { return queue_.empty() && busy_ == 0; });
  throw_if_failed();
}

uint64_t SheetPngWriter::written() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return written_;
}

void SheetPngWriter::work() {
  std::unique_lock<std::mutex> lock(mutex_);
  for (;;) {
    changed_.wait(lock, [&] { return !queue_.empty() || stopping_; });
    if (queue_.empty()) return;  // stopping, and nothing left
    auto [sheet, path] = std::move(queue_.front());
    queue_.pop_front();
    ++busy_;
    lock.unlock();
    changed_.notify_all();  // a slot is free for write()

    std::string error;
    try {
      if (!cv::imwrite(path.string(), sheet)) error = "cannot write sheet " + path.string();
    } catch (const cv::Exception& e) {
      error = "cannot write sheet " + path.string() + ": " + e.what();
    }
    sheet.release();  // before taking the lock: the renderer may reuse the buffer sooner

    lock.lock();
    --busy_;
    if (error.empty())
      ++written_;
    else if (error_.empty())
      error_ = error;
    changed_.notify_all();
  }
}

}  // namespace covlm::review
