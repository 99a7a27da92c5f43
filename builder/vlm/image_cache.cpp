#include "builder/vlm/image_cache.h"

#include <chrono>
#include <stdexcept>

#include "builder/util/sha256.h"

namespace covlm::vlm {

template <typename Encode>
ImageCache::Image ImageCache::get_or_encode(const Key& key, Encode&& encode) {
  std::shared_future<Image> existing;
  std::promise<Image> promise;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (auto k = known_.find(key); k != known_.end()) return k->second;
    if (auto it = entries_.find(key); it != entries_.end()) {
      existing = it->second;
    } else {
      entries_.emplace(key, promise.get_future().share());
      ++encodes_;
    }
  }
  // Waited for outside the lock: another thread may still be encoding this very image.
  if (existing.valid()) return existing.get();
  try {
    Image image = std::make_shared<const EncodedImage>(encode());
    promise.set_value(image);
    return image;
  } catch (...) {
    // Waiters see the error; later callers try again rather than inherit it.
    promise.set_exception(std::current_exception());
    std::lock_guard<std::mutex> lock(mutex_);
    entries_.erase(key);
    throw;
  }
}

ImageCache::Image ImageCache::get_file(const std::filesystem::path& path, int64_t pixel_budget) {
  const std::string bytes = read_file_bytes(path);
  const std::string sha = sha256_hex(bytes);
  return get_or_encode({sha, pixel_budget}, [&] {
    if (store_ != nullptr)
      if (std::optional<EncodedImage> kept = store_->load(sha, pixel_budget)) {
        std::lock_guard<std::mutex> lock(mutex_);
        ++store_hits_;
        return std::move(*kept);
      }
    try {
      EncodedImage image = encode_image_bytes(bytes, pixel_budget);
      image.source_kind = "file";
      if (store_ != nullptr) store_->save(image);
      return image;
    } catch (const std::runtime_error& e) {
      throw std::runtime_error(path.string() + ": " + e.what());
    }
  });
}

ImageCache::Image ImageCache::get_bytes(std::string_view bytes, int64_t pixel_budget) {
  return get_or_encode({sha256_hex(bytes), pixel_budget},
                       [&] { return encode_image_bytes(bytes, pixel_budget); });
}

namespace {
std::pair<std::string, int64_t> blank_key(int width, int height) {  // an ImageCache key
  return {"blank:" + std::to_string(width) + "x" + std::to_string(height), 0};
}
}  // namespace

ImageCache::Image ImageCache::get_blank(int width, int height) {
  return get_or_encode(blank_key(width, height),
                       [&] { return encode_blank_image(width, height); });
}

void ImageCache::add_known(const EncodedImage& record) {
  const Key key = record.source_kind == "blank" ? blank_key(record.width, record.height)
                                                : Key{record.source_sha256, record.pixel_budget};
  std::lock_guard<std::mutex> lock(mutex_);
  known_[key] = std::make_shared<const EncodedImage>(record);
}

size_t ImageCache::encode_count() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return encodes_ - store_hits_;
}

size_t ImageCache::store_hits() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return store_hits_;
}

size_t ImageCache::size() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return entries_.size();
}

size_t ImageCache::release_unused() {
  std::lock_guard<std::mutex> lock(mutex_);
  size_t released = 0;
  for (auto it = entries_.begin(); it != entries_.end();) {
    const auto& f = it->second;
    const bool ready = f.wait_for(std::chrono::seconds(0)) == std::future_status::ready;
    bool unused = false;
    if (ready) {
      try {
        unused = f.get().use_count() == 1;
      } catch (...) {
        unused = true;  // a failed encoding: nothing to keep
      }
    }
    if (unused) {
      it = entries_.erase(it);
      ++released;
    } else {
      ++it;
    }
  }
  return released;
}

}  // namespace covlm::vlm
