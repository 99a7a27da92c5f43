// Camera images as the VLM receives them: decoded (JPEG or PNG), resized to a pixel budget on
// Qwen3-VL's 32-pixel grid, re-encoded as JPEG and base64'd into a data URL. Sending sizes that
// are already multiples of 32 and within the server's max_pixels means the server's own
// preprocessor leaves them alone, so the pixels the model sees are the ones we hashed.
#pragma once

#include <cstdint>
#include <filesystem>
#include <memory>
#include <string>
#include <string_view>

namespace covlm::vlm {

constexpr int kVisualGrid = 32;   // Qwen3-VL: 16-pixel patches merged 2x2 into one token
constexpr int kJpegQuality = 90;  // fixed, so an image's encoding depends on the budget alone
// The encoder's version: raised whenever a step that changes the bytes sent changes (the resize
// rule, the interpolation, the decode scale, the JPEG quality or library). Encoded images kept
// on disk carry it, and request keys name it (encoder_key_suffix), so an encoder change never
// reuses an old image or an old answer.
constexpr int kImageEncoderVersion = 1;

// What a request key appends to an image's key to name the encoder: "" for version 1 (every
// key made before the version was named is a version-1 key), "~encN" for version N after it.
std::string encoder_key_suffix(int version = kImageEncoderVersion);

struct PixelSize {
  int width = 0;
  int height = 0;
  friend bool operator==(const PixelSize&, const PixelSize&) = default;
};

// The resize rule (docs/vlm-client.md). s = min(1, sqrt(budget / (w*h))) scales the original
// to the budget without upscaling. The candidates are the four multiple-of-32 sizes around
// (w*s, h*s): each side rounded down or up to the grid (at least 32). Candidates over the
// budget are dropped; of the rest, the one whose aspect ratio is closest to the original's (in
// log ratio) wins, a tie going to the area nearest the scaled original's. Rounding up adds
// under 32 pixels to a side, the only upscale allowed, and only when the original side is not
// on the grid; an original whose sides are multiples of 32 and whose area fits is kept as is.
// Throws std::invalid_argument for non-positive sizes or a budget below 32*32.
PixelSize fit_to_pixel_budget(int width, int height, int64_t pixel_budget);

struct EncodedImage {
  std::string source_kind;    // "file", "bytes" or "blank"
  std::string source_sha256;  // of the source bytes as read ("" for blank)
  int source_width = 0;
  int source_height = 0;
  int width = 0;  // as sent
  int height = 0;
  int64_t pixel_budget = 0;  // 0 for blank
  int jpeg_quality = kJpegQuality;
  std::string jpeg_sha256;  // of the JPEG bytes sent (decoded from the data URL)
  size_t jpeg_size = 0;     // bytes
  std::string data_url;     // "data:image/jpeg;base64,<...>"

  std::string_view base64() const;  // data_url without its prefix
};

// The libjpeg decode scale (8, 4, 2, or 1 for a full decode) for a width x height JPEG sent at
// `target`: the largest whose reduced picture, ceil(side / scale), still covers the target. The
// DCT-domain reduction skips most of the decoding work and leaves the area resize a quarter of
// the pixels or fewer (a 1920x1080 frame at 262,144 pixels: decoded at 960x540, sent 672x384).
int jpeg_decode_scale(int width, int height, PixelSize target);

// Decodes JPEG or PNG bytes (EXIF orientation applied, alpha dropped, grey made colour),
// resizes by fit_to_pixel_budget (INTER_AREA when shrinking) and encodes. A JPEG whose header
// gives its size and holds no Exif block (whose orientation could swap the sides) is decoded at
// jpeg_decode_scale. Throws std::runtime_error for other formats or undecodable data.
EncodedImage encode_image_bytes(std::string_view bytes, int64_t pixel_budget);
EncodedImage encode_image_file(const std::filesystem::path& path, int64_t pixel_budget);

// A black JPEG of exactly width x height: the "blank roadside" control, sized like the image
// it replaces (pass that image's encoded width and height).
EncodedImage encode_blank_image(int width, int height);

// Sets jpeg_sha256, jpeg_size and data_url from the JPEG bytes sent (an image kept on disk).
void set_jpeg(EncodedImage& image, std::string_view jpeg_bytes);

// The data URL as a string pointer that shares ownership of the image (no copy), for
// ContentPart image parts.
std::shared_ptr<const std::string> data_url_of(std::shared_ptr<const EncodedImage> image);

}  // namespace covlm::vlm
