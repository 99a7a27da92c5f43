// A JPEG that already is what the server should see (sides multiples of 32, within the pixel
// budget, no EXIF block that could rotate it) is sent as its own bytes: no decode, no second
// lossy encoding. The release's annotated CDQA views are such files (docs/cdqa-views.md), so
// the model sees exactly the released bytes and the run spends no time re-encoding them.
#pragma once

#include <cstdint>
#include <optional>
#include <string_view>

#include "builder/vlm/image_encoding.h"

namespace covlm::vlm {

struct JpegSize {
  int width = 0, height = 0;
  bool exif = false;  // an APP1 Exif segment before the frame header
};
// From the markers before the first frame header (SOF0-SOF15 but DHT, JPG, DAC); nullopt when the
// bytes are not a JPEG or end first.
std::optional<JpegSize> read_jpeg_size(std::string_view bytes);

// The image as sent unchanged (source_kind "file", jpeg_sha256 == source_sha256), or nullopt when
// it must go through encode_image_bytes: not a JPEG, EXIF present, or fit_to_pixel_budget would
// change its size.
std::optional<EncodedImage> pass_through_jpeg(std::string_view bytes, int64_t pixel_budget);

}  // namespace covlm::vlm
