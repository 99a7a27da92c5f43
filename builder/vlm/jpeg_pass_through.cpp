#include "builder/vlm/jpeg_pass_through.h"

#include "builder/util/sha256.h"
#include "builder/vlm/base64.h"

namespace covlm::vlm {

std::optional<JpegSize> read_jpeg_size(std::string_view b) {
  auto byte = [&](size_t i) { return static_cast<unsigned char>(b[i]); };
  if (b.size() < 4 || byte(0) != 0xFF || byte(1) != 0xD8) return std::nullopt;
  JpegSize s;
  size_t i = 2;
  while (i + 4 <= b.size()) {
    if (byte(i) != 0xFF) return std::nullopt;
    const unsigned char m = byte(i + 1);
    if (m == 0xFF) {  // fill byte
      ++i;
      continue;
    }
    const size_t len = (size_t{byte(i + 2)} << 8) | byte(i + 3);
    if (len < 2 || i + 2 + len > b.size()) return std::nullopt;
    if (m == 0xE1 && len >= 8 && b.substr(i + 4, 6) == std::string_view("Exif\0\0", 6)) s.exif = true;
    if (m >= 0xC0 && m <= 0xCF && m != 0xC4 && m != 0xC8 && m != 0xCC) {
      if (len < 7) return std::nullopt;
      s.height = static_cast<int>((size_t{byte(i + 5)} << 8) | byte(i + 6));
      s.width = static_cast<int>((size_t{byte(i + 7)} << 8) | byte(i + 8));
      if (s.width <= 0 || s.height <= 0) return std::nullopt;
      return s;
    }
    i += 2 + len;
  }
  return std::nullopt;
}

std::optional<EncodedImage> pass_through_jpeg(std::string_view bytes, int64_t pixel_budget) {
  const auto size = read_jpeg_size(bytes);
  if (!size || size->exif) return std::nullopt;
  if (fit_to_pixel_budget(size->width, size->height, pixel_budget) != PixelSize{size->width, size->height})
    return std::nullopt;
  EncodedImage e;
  e.source_kind = "file";
  e.source_sha256 = sha256_hex(bytes);
  e.source_width = e.width = size->width;
  e.source_height = e.height = size->height;
  e.pixel_budget = pixel_budget;
  e.jpeg_quality = 0;  // not re-encoded: the file's own
  e.jpeg_sha256 = e.source_sha256;
  e.jpeg_size = bytes.size();
  e.data_url = base64_encode(bytes, "data:image/jpeg;base64,");
  return e;
}

}  // namespace covlm::vlm
