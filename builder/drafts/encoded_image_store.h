// export-batch's on-disk cache of encoded images (docs/batch-drafting.md): each file that is
// decoded, resized and encoded once is kept as the JPEG sent and its record, keyed by the
// source file's SHA-256 and the pixel budget, and carries the encoder version; later rounds
// read it instead of decoding again. A file that is cut short, damaged, or from another encoder
// version is ignored (named once in the log) and rewritten.
#pragma once

#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <mutex>
#include <optional>
#include <string>

#include "builder/vlm/image_cache.h"

namespace covlm::drafts {

class EncodedImageStore : public vlm::EncodedStore {
 public:
  // `dir` is created when the first image is saved. `log`: where an ignored file is named (null: nowhere).
  EncodedImageStore(std::filesystem::path dir, FILE* log);

  std::optional<vlm::EncodedImage> load(const std::string& source_sha256, int64_t pixel_budget) override;
  // Never throws: an image that cannot be kept is only encoded again next time (said once).
  void save(const vlm::EncodedImage& image) override;

  const std::filesystem::path& dir() const { return dir_; }
  int64_t loaded() const;
  int64_t ignored() const;  // files found but unusable (then rewritten)

 private:
  std::filesystem::path file_for(const std::string& source_sha256, int64_t pixel_budget) const;
  void note(const std::string& line);

  std::filesystem::path dir_;
  FILE* log_;
  mutable std::mutex m_;
  int64_t loaded_ = 0, ignored_ = 0;
  bool save_failed_ = false;
};

// Where a work database's store is: "<folder>/<name>.encoded-images/" beside it.
std::filesystem::path encoded_images_dir(const std::filesystem::path& work_db);

}  // namespace covlm::drafts
