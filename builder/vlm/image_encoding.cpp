#include "builder/vlm/image_encoding.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <stdexcept>
#include <vector>

#include "builder/util/sha256.h"
#include "builder/vlm/base64.h"
#include "builder/vlm/jpeg_pass_through.h"

namespace covlm::vlm {
namespace {
constexpr std::string_view kPrefix = "data:image/jpeg;base64,";

bool is_jpeg(std::string_view b) {
  return b.size() >= 3 && static_cast<unsigned char>(b[0]) == 0xFF &&
         static_cast<unsigned char>(b[1]) == 0xD8 && static_cast<unsigned char>(b[2]) == 0xFF;
}

bool is_png(std::string_view b) {
  static constexpr std::string_view kMagic("\x89PNG\r\n\x1a\n", 8);
  return b.substr(0, kMagic.size()) == kMagic;
}

EncodedImage finish(const cv::Mat& pixels, EncodedImage info) {
  std::vector<unsigned char> jpeg;
  if (!cv::imencode(".jpg", pixels, jpeg, {cv::IMWRITE_JPEG_QUALITY, kJpegQuality}))
    throw std::runtime_error("image encoding: JPEG encoding failed");
  const std::string_view bytes(reinterpret_cast<const char*>(jpeg.data()), jpeg.size());
  info.width = pixels.cols;
  info.height = pixels.rows;
  info.jpeg_quality = kJpegQuality;
  set_jpeg(info, bytes);
  return info;
}

int decode_flag(int scale) {
  switch (scale) {
    case 8: return cv::IMREAD_REDUCED_COLOR_8;
    case 4: return cv::IMREAD_REDUCED_COLOR_4;
    case 2: return cv::IMREAD_REDUCED_COLOR_2;
    default: return cv::IMREAD_COLOR;
  }
}
}  // namespace

std::string encoder_key_suffix(int version) { return version == 1 ? "" : "~enc" + std::to_string(version); }

void set_jpeg(EncodedImage& image, std::string_view jpeg_bytes) {
  image.jpeg_sha256 = sha256_hex(jpeg_bytes);
  image.jpeg_size = jpeg_bytes.size();
  image.data_url = base64_encode(jpeg_bytes, kPrefix);
}

int jpeg_decode_scale(int width, int height, PixelSize target) {
  for (int k : {8, 4, 2})
    if ((width + k - 1) / k >= target.width && (height + k - 1) / k >= target.height) return k;
  return 1;
}

PixelSize fit_to_pixel_budget(int width, int height, int64_t pixel_budget) {
  if (width <= 0 || height <= 0)
    throw std::invalid_argument("fit_to_pixel_budget: image size must be positive");
  if (pixel_budget < int64_t{kVisualGrid} * kVisualGrid)
    throw std::invalid_argument("fit_to_pixel_budget: budget below one 32x32 tile");
  const double area = static_cast<double>(width) * static_cast<double>(height);
  const double s = std::min(1.0, std::sqrt(static_cast<double>(pixel_budget) / area));
  const double ideal_w = width * s / kVisualGrid;  // in grid units
  const double ideal_h = height * s / kVisualGrid;
  const double aspect = std::log(static_cast<double>(width) / height);
  const std::array<int64_t, 2> ws{std::max<int64_t>(1, static_cast<int64_t>(std::floor(ideal_w))),
                                  std::max<int64_t>(1, static_cast<int64_t>(std::ceil(ideal_w)))};
  const std::array<int64_t, 2> hs{std::max<int64_t>(1, static_cast<int64_t>(std::floor(ideal_h))),
                                  std::max<int64_t>(1, static_cast<int64_t>(std::ceil(ideal_h)))};
  const double ideal_area = ideal_w * ideal_h * kVisualGrid * kVisualGrid;
  PixelSize best;
  double best_error = 0;
  int64_t best_area = 0;
  for (int64_t a : ws) {
    for (int64_t b : hs) {
      const int64_t w = a * kVisualGrid, h = b * kVisualGrid;
      if (w * h > pixel_budget) continue;
      const double error =
          std::abs(std::log(static_cast<double>(w) / static_cast<double>(h)) - aspect);
      const bool tie = best_area > 0 && std::abs(error - best_error) <= 1e-12;
      const bool nearer_area = std::abs(static_cast<double>(w * h) - ideal_area) <
                               std::abs(static_cast<double>(best_area) - ideal_area);
      if (best_area == 0 || (!tie && error < best_error) || (tie && nearer_area)) {
        best = {static_cast<int>(w), static_cast<int>(h)};
        best_error = error;
        best_area = w * h;
      }
    }
  }
  if (best_area == 0) {
    // Only when even the rounded-down size overflows: a very thin image whose short side
    // was lifted to one tile. Shrink the long side until the area fits.
    int64_t a = ws[0], b = hs[0];
    while (a * b * kVisualGrid * kVisualGrid > pixel_budget) (a >= b ? a : b) -= 1;
    best = {static_cast<int>(a * kVisualGrid), static_cast<int>(b * kVisualGrid)};
  }
  return best;
}

std::string_view EncodedImage::base64() const {
  std::string_view url(data_url);
  return url.substr(std::min(url.size(), kPrefix.size()));
}

EncodedImage encode_image_bytes(std::string_view bytes, int64_t pixel_budget) {
  if (!is_jpeg(bytes) && !is_png(bytes))
    throw std::runtime_error("image encoding: not a JPEG or PNG image");
  const cv::Mat raw(1, static_cast<int>(bytes.size()), CV_8UC1, const_cast<char*>(bytes.data()));
  const auto header = is_jpeg(bytes) ? read_jpeg_size(bytes) : std::nullopt;
  int scale = 1;
  if (header && !header->exif)
    scale = jpeg_decode_scale(header->width, header->height,
                              fit_to_pixel_budget(header->width, header->height, pixel_budget));
  cv::Mat decoded = cv::imdecode(raw, decode_flag(scale));
  const int source_width = scale == 1 ? decoded.cols : header->width;
  const int source_height = scale == 1 ? decoded.rows : header->height;
  if (decoded.empty()) throw std::runtime_error("image encoding: cannot decode the image");
  const PixelSize size = fit_to_pixel_budget(source_width, source_height, pixel_budget);
  if (scale != 1 && (decoded.cols < size.width || decoded.rows < size.height))
    decoded = cv::imdecode(raw, cv::IMREAD_COLOR);  // a decoder that scaled otherwise
  cv::Mat resized = decoded;
  if (size.width != decoded.cols || size.height != decoded.rows) {
    const bool shrink = size.width <= decoded.cols && size.height <= decoded.rows;
    cv::resize(decoded, resized, cv::Size(size.width, size.height), 0, 0,
               shrink ? cv::INTER_AREA : cv::INTER_LINEAR);
  }
  EncodedImage info;
  info.source_kind = "bytes";
  info.source_sha256 = sha256_hex(bytes);
  info.source_width = source_width;
  info.source_height = source_height;
  info.pixel_budget = pixel_budget;
  return finish(resized, std::move(info));
}

EncodedImage encode_image_file(const std::filesystem::path& path, int64_t pixel_budget) {
  const std::string bytes = read_file_bytes(path);
  try {
    EncodedImage info = encode_image_bytes(bytes, pixel_budget);
    info.source_kind = "file";
    return info;
  } catch (const std::runtime_error& e) {
    throw std::runtime_error(path.string() + ": " + e.what());
  }
}

EncodedImage encode_blank_image(int width, int height) {
  if (width <= 0 || height <= 0)
    throw std::invalid_argument("encode_blank_image: size must be positive");
  EncodedImage info;
  info.source_kind = "blank";
  info.source_width = width;
  info.source_height = height;
  return finish(cv::Mat(height, width, CV_8UC3, cv::Scalar(0, 0, 0)), std::move(info));
}

std::shared_ptr<const std::string> data_url_of(std::shared_ptr<const EncodedImage> image) {
  const std::string* url = &image->data_url;
  return std::shared_ptr<const std::string>(std::move(image), url);
}

}  // namespace covlm::vlm
