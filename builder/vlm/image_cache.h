// Encoded images shared by every request that shows them: each (source content, budget) pair is
// decoded, resized and encoded once per run, however many requests (L2, L3, L4, controls) use
// it, and however many threads ask at once.
#pragma once

#include <cstdint>
#include <filesystem>
#include <future>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <string_view>
#include <utility>

#include "builder/vlm/image_encoding.h"

namespace covlm::vlm {

// Encoded images kept across runs (export-batch's on-disk cache, builder/drafts/
// encoded_image_store.h): asked before a file is decoded, told of every file encoded.
class EncodedStore {
 public:
  virtual ~EncodedStore() = default;
  // The image of that source and budget as this encoder version made it; nullopt when none.
  virtual std::optional<EncodedImage> load(const std::string& source_sha256, int64_t pixel_budget) = 0;
  virtual void save(const EncodedImage& image) = 0;
};

class ImageCache {
 public:
  using Image = std::shared_ptr<const EncodedImage>;

  // Keyed by the SHA-256 of the file's bytes (read and hashed on every call, so a changed file
  // is never served stale), not by its path. Errors propagate and are not cached.
  Image get_file(const std::filesystem::path& path, int64_t pixel_budget);
  Image get_bytes(std::string_view bytes, int64_t pixel_budget);
  Image get_blank(int width, int height);

  // Drops the finished entries nobody else holds: a long run keeps only the images of the
  // frames in progress. An image asked for again after that is encoded (and counted) again.
  size_t release_unused();

  // An image known by its record alone (encoded by an earlier process; no data_url): get_file and
  // get_blank return it instead of encoding, for a caller that needs only the keys and hashes of
  // what was sent (import-batch). Never released.
  void add_known(const EncodedImage& record);

  // Files are looked up in `store` before they are decoded, and saved to it once encoded
  // (null: none). Set before the first get.
  void set_store(EncodedStore* store) { store_ = store; }

  size_t encode_count() const;  // encodings performed (a cache or store hit does not count)
  size_t store_hits() const;    // files taken from the store instead
  size_t size() const;          // entries held

 private:
  using Key = std::pair<std::string, int64_t>;  // source sha256 (or "blank:WxH"), budget
  template <typename Encode>
  Image get_or_encode(const Key& key, Encode&& encode);

  mutable std::mutex mutex_;
  std::map<Key, std::shared_future<Image>> entries_;
  std::map<Key, Image> known_;
  size_t encodes_ = 0, store_hits_ = 0;
  EncodedStore* store_ = nullptr;
};

}  // namespace covlm::vlm
