#include "builder/drafts/encoded_image_store.h"

#include <fstream>
#include <sstream>

#include <nlohmann/json.hpp>

#include "builder/util/sha256.h"
#include "builder/vlm/base64.h"

namespace covlm::drafts {
namespace {
namespace fs = std::filesystem;
using json = nlohmann::json;

constexpr const char* kStoreFormat = "covlm-encoded-image-v1";
}  // namespace

fs::path encoded_images_dir(const fs::path& work_db) {
  fs::path dir = work_db;
  dir += ".encoded-images";
  return dir;
}

EncodedImageStore::EncodedImageStore(fs::path dir, FILE* log) : dir_(std::move(dir)), log_(log) {}

fs::path EncodedImageStore::file_for(const std::string& source_sha256, int64_t pixel_budget) const {
  return dir_ / (source_sha256 + "-" + std::to_string(pixel_budget) + ".jpg-record");
}

void EncodedImageStore::note(const std::string& line) {
  if (log_) std::fprintf(log_, "export-batch: %s\n", line.c_str());
}

// One header line (the record, as JSON), then the JPEG bytes sent.
std::optional<vlm::EncodedImage> EncodedImageStore::load(const std::string& source_sha256, int64_t pixel_budget) {
  const fs::path file = file_for(source_sha256, pixel_budget);
  std::ifstream in(file, std::ios::binary);
  if (!in) return std::nullopt;
  std::string header;
  std::getline(in, header);
  std::stringstream rest;
  rest << in.rdbuf();
  const std::string jpeg = rest.str();
  const json h = json::parse(header, nullptr, false);
  std::string why;
  if (!h.is_object() || h.value("format", "") != kStoreFormat) why = "not an encoded-image record";
  else if (h.value("encoder_version", 0) != vlm::kImageEncoderVersion)
    why = "made by encoder version " + std::to_string(h.value("encoder_version", 0)) + ", not " + std::to_string(vlm::kImageEncoderVersion);
  else if (h.value("source_sha256", "") != source_sha256 || h.value("pixel_budget", int64_t{0}) != pixel_budget)
    why = "the record is of another source or budget";
  else if (jpeg.size() != h.value("jpeg_size", size_t{0}) || sha256_hex(jpeg) != h.value("jpeg_sha256", ""))
    why = "cut short or damaged (its JPEG does not match its record)";
  if (!why.empty()) {
    {
      std::lock_guard<std::mutex> l(m_);
      ++ignored_;
    }
    note(file.string() + ": " + why + ": ignored, the image is encoded again and the file rewritten");
    return std::nullopt;
  }
  vlm::EncodedImage im;
  im.source_kind = "file";
  im.source_sha256 = source_sha256;
  im.pixel_budget = pixel_budget;
  im.source_width = h.value("source_width", 0);
  im.source_height = h.value("source_height", 0);
  im.width = h.value("width", 0);
  im.height = h.value("height", 0);
  im.jpeg_quality = h.value("jpeg_quality", vlm::kJpegQuality);
  vlm::set_jpeg(im, jpeg);
  std::lock_guard<std::mutex> l(m_);
  ++loaded_;
  return im;
}

void EncodedImageStore::save(const vlm::EncodedImage& image) {
  try {
    const std::string_view b64 = image.base64();
    const auto jpeg = vlm::base64_decode(b64);
    if (!jpeg) throw std::runtime_error("the image's data URL is not base64");
    const json h = {{"format", kStoreFormat},
                    {"encoder_version", vlm::kImageEncoderVersion},
                    {"source_sha256", image.source_sha256},
                    {"pixel_budget", image.pixel_budget},
                    {"source_width", image.source_width},
                    {"source_height", image.source_height},
                    {"width", image.width},
                    {"height", image.height},
                    {"jpeg_quality", image.jpeg_quality},
                    {"jpeg_size", jpeg->size()},
                    {"jpeg_sha256", image.jpeg_sha256}};
    fs::create_directories(dir_);
    const fs::path file = file_for(image.source_sha256, image.pixel_budget);
    fs::path part = file;
    part += ".part";
    {
      std::ofstream out(part, std::ios::binary | std::ios::trunc);
      out << h.dump() << "\n";
      out.write(jpeg->data(), static_cast<std::streamsize>(jpeg->size()));
      out.close();
      if (out.fail()) throw std::runtime_error(part.string() + ": cannot write (disk full?)");
    }
    fs::rename(part, file);  // a reader never sees half a file under the final name
  } catch (const std::exception& e) {
    bool first = false;
    {
      std::lock_guard<std::mutex> l(m_);
      first = !save_failed_;
      save_failed_ = true;
    }
    if (first) note("the encoded-image cache " + dir_.string() + " could not be written (" + e.what() + "); images are encoded again next round");
  }
}

int64_t EncodedImageStore::loaded() const {
  std::lock_guard<std::mutex> l(m_);
  return loaded_;
}

int64_t EncodedImageStore::ignored() const {
  std::lock_guard<std::mutex> l(m_);
  return ignored_;
}

}  // namespace covlm::drafts
