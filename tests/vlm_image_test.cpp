// The image encoder for drafting: the 32-pixel grid and pixel budget, JPEG + base64 output that
// decodes back, the content-keyed cache, the blank control image.
#include <gtest/gtest.h>
#include <openssl/evp.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "builder/util/parallel.h"
#include "builder/util/sha256.h"
#include "builder/vlm/base64.h"
#include "builder/vlm/image_cache.h"
#include "builder/vlm/image_encoding.h"
#include "tests/fixtures.h"

namespace covlm::vlm {
namespace {
namespace fs = std::filesystem;

int ceil32(int v) { return (v + 31) / 32 * 32; }

// A smooth gradient with a few shapes: compresses like a photo, not like a flat field.
cv::Mat test_picture(int width, int height) {
  cv::Mat m(height, width, CV_8UC3);
  for (int y = 0; y < height; ++y)
    for (int x = 0; x < width; ++x)
      m.at<cv::Vec3b>(y, x) = {static_cast<uchar>(255 * x / width),
                               static_cast<uchar>(255 * y / height),
                               static_cast<uchar>((x + y) % 256)};
  cv::circle(m, {width / 3, height / 2}, height / 4, {0, 0, 255}, -1);
  cv::rectangle(m, {width / 2, height / 4}, {width * 3 / 4, height * 3 / 4}, {255, 255, 255}, -1);
  return m;
}

fs::path write_picture(const fs::path& dir, const std::string& name, int width, int height) {
  const fs::path p = dir / name;
  if (!cv::imwrite(p.string(), test_picture(width, height)))
    throw std::runtime_error("imwrite failed");
  return p;
}

TEST(VlmImage, KnownSizesForFullHd) {
  EXPECT_EQ(fit_to_pixel_budget(1920, 1080, 262144), (PixelSize{672, 384}));
  EXPECT_EQ(fit_to_pixel_budget(1920, 1080, 1048576), (PixelSize{1344, 768}));
  EXPECT_EQ(fit_to_pixel_budget(1080, 1920, 262144), (PixelSize{384, 672}));
}

TEST(VlmImage, SizesAreOnTheGridWithinBudgetAndCloseInAspect) {
  const std::vector<std::pair<int, int>> sizes{
      {1920, 1080}, {1080, 1920}, {1280, 720}, {4000, 3000}, {640, 480},   {1000, 1000},
      {1000, 700},  {1600, 1200}, {100, 37},   {3840, 200},  {2048, 1536}, {33, 33}};
  for (const int64_t budget : {int64_t{50176}, int64_t{262144}, int64_t{1048576}}) {
    for (const auto& [w, h] : sizes) {
      const PixelSize s = fit_to_pixel_budget(w, h, budget);
      SCOPED_TRACE(std::to_string(w) + "x" + std::to_string(h) + " @ " + std::to_string(budget) +
                   " -> " + std::to_string(s.width) + "x" + std::to_string(s.height));
      EXPECT_EQ(s.width % 32, 0);
      EXPECT_EQ(s.height % 32, 0);
      EXPECT_GE(s.width, 32);
      EXPECT_GE(s.height, 32);
      EXPECT_LE(int64_t{s.width} * s.height, budget);
      // Never beyond the original, except rounding an off-grid side up to the grid.
      EXPECT_LE(s.width, ceil32(w));
      EXPECT_LE(s.height, ceil32(h));
      // Each side within one grid step of the exact scaled size (when that is at least a tile).
      const double scale = std::min(1.0, std::sqrt(static_cast<double>(budget) / (double(w) * h)));
      if (w * scale >= 32) {
        EXPECT_LT(std::abs(s.width - w * scale), 32.0);
      }
      if (h * scale >= 32) {
        EXPECT_LT(std::abs(s.height - h * scale), 32.0);
      }
    }
  }
}

TEST(VlmImage, OnGridOriginalsWithinBudgetAreKept) {
  EXPECT_EQ(fit_to_pixel_budget(640, 480, 1048576), (PixelSize{640, 480}));
  EXPECT_EQ(fit_to_pixel_budget(1024, 1024, 1048576), (PixelSize{1024, 1024}));
  EXPECT_EQ(fit_to_pixel_budget(1000, 700, 1048576), (PixelSize{992, 704}));  // nearest aspect
  EXPECT_EQ(fit_to_pixel_budget(33, 33, 1048576), (PixelSize{32, 32}));       // tie: nearest area
  EXPECT_THROW(fit_to_pixel_budget(0, 10, 1048576), std::invalid_argument);
  EXPECT_THROW(fit_to_pixel_budget(10, 10, 1000), std::invalid_argument);
}

TEST(VlmImage, EncodesAFileIntoADecodableDataUrl) {
  const fs::path dir = testing::temp_dir("vlm_image_encode");
  for (const std::string name : {"front.jpg", "front.png"}) {
    const fs::path file = write_picture(dir, name, 1920, 1080);
    const EncodedImage img = encode_image_file(file, 262144);
    SCOPED_TRACE(name);
    EXPECT_EQ(img.source_kind, "file");
    EXPECT_EQ(img.source_sha256, sha256_file_hex(file));
    EXPECT_EQ(img.source_width, 1920);
    EXPECT_EQ(img.source_height, 1080);
    EXPECT_EQ(img.width, 672);
    EXPECT_EQ(img.height, 384);
    EXPECT_EQ(img.pixel_budget, 262144);
    EXPECT_EQ(img.jpeg_quality, 90);
    ASSERT_EQ(img.data_url.rfind("data:image/jpeg;base64,", 0), 0u);
    const auto jpeg = base64_decode(img.base64());
    ASSERT_TRUE(jpeg.has_value());
    EXPECT_EQ(jpeg->size(), img.jpeg_size);
    EXPECT_EQ(sha256_hex(*jpeg), img.jpeg_sha256);
    const cv::Mat back = cv::imdecode(
        cv::Mat(1, static_cast<int>(jpeg->size()), CV_8UC1, const_cast<char*>(jpeg->data())),
        cv::IMREAD_COLOR);
    ASSERT_FALSE(back.empty());
    EXPECT_EQ(back.cols, 672);
    EXPECT_EQ(back.rows, 384);
    // Same input, same output: the encoding is a function of the bytes and the budget.
    EXPECT_EQ(encode_image_file(file, 262144).jpeg_sha256, img.jpeg_sha256);
  }
}

TEST(VlmImage, AJpegIsDecodedAtTheLargestScaleThatStillCoversTheTarget) {
  EXPECT_EQ(jpeg_decode_scale(1920, 1080, fit_to_pixel_budget(1920, 1080, 262144)), 2);   // 960x540 for 672x384
  EXPECT_EQ(jpeg_decode_scale(1920, 1080, fit_to_pixel_budget(1920, 1080, 1048576)), 1);  // 1344x768 needs it all
  EXPECT_EQ(jpeg_decode_scale(4000, 3000, fit_to_pixel_budget(4000, 3000, 262144)), 4);
  EXPECT_EQ(jpeg_decode_scale(4000, 3000, fit_to_pixel_budget(4000, 3000, 50176)), 8);
  EXPECT_EQ(jpeg_decode_scale(1000, 700, fit_to_pixel_budget(1000, 700, 1048576)), 1);  // 992x704: a tiny upscale
  EXPECT_EQ(jpeg_decode_scale(1344, 768, PixelSize{672, 384}), 2);  // exactly half still covers it
}

TEST(VlmImage, AReducedDecodeLooksLikeAShrinkOfTheFullPicture) {
  const fs::path dir = testing::temp_dir("vlm_image_reduced");
  const fs::path file = write_picture(dir, "front.jpg", 1920, 1080);
  const EncodedImage img = encode_image_file(file, 262144);
  const auto jpeg = base64_decode(img.base64());
  ASSERT_TRUE(jpeg.has_value());
  const cv::Mat sent = cv::imdecode(cv::Mat(1, static_cast<int>(jpeg->size()), CV_8UC1, const_cast<char*>(jpeg->data())),
                                    cv::IMREAD_COLOR);
  cv::Mat full_shrink;
  cv::resize(cv::imread(file.string(), cv::IMREAD_COLOR), full_shrink, cv::Size(672, 384), 0, 0, cv::INTER_AREA);
  ASSERT_EQ(sent.size(), full_shrink.size());
  EXPECT_GT(cv::PSNR(sent, full_shrink), 30.0);
}

TEST(VlmImage, AJpegWithExifOrientationIsTurnedNotReduced) {
  // An Exif block whose orientation 6 turns the 1920x1080 frame upright as 1080x1920.
  const fs::path dir = testing::temp_dir("vlm_image_exif");
  std::string bytes = read_file_bytes(write_picture(dir, "front.jpg", 1920, 1080));
  const std::string tiff = std::string("MM\0\x2A\0\0\0\x08", 8) + std::string("\0\x01", 2) +
                           std::string("\x01\x12\0\x03\0\0\0\x01\0\x06\0\0", 12) + std::string(4, '\0');
  const std::string body = std::string("Exif\0\0", 6) + tiff;
  const size_t len = body.size() + 2;
  bytes.insert(2, std::string{'\xFF', '\xE1', static_cast<char>(len >> 8), static_cast<char>(len & 0xFF)} + body);
  const EncodedImage img = encode_image_bytes(bytes, 262144);
  EXPECT_EQ(img.source_width, 1080);
  EXPECT_EQ(img.source_height, 1920);
  EXPECT_EQ(img.width, 384);
  EXPECT_EQ(img.height, 672);
}

TEST(VlmImage, RejectsWhatIsNotJpegOrPng) {
  EXPECT_THROW(encode_image_bytes("GIF89a....", 262144), std::runtime_error);
  EXPECT_THROW(encode_image_bytes("", 262144), std::runtime_error);
  EXPECT_THROW(encode_image_bytes("\xFF\xD8\xFF garbage", 262144), std::runtime_error);
  const fs::path dir = testing::temp_dir("vlm_image_reject");
  std::ofstream(dir / "notes.jpg") << "not an image";
  try {
    encode_image_file(dir / "notes.jpg", 262144);
    FAIL() << "expected a throw";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("notes.jpg"), std::string::npos) << e.what();
  }
}

TEST(VlmImage, CacheEncodesEachContentOncePerBudget) {
  const fs::path dir = testing::temp_dir("vlm_image_cache");
  const fs::path a = write_picture(dir, "a.png", 1280, 720);
  const fs::path a_copy = dir / "a_copy.png";
  fs::copy_file(a, a_copy);
  const fs::path b = write_picture(dir, "b.png", 800, 600);
  ImageCache cache;
  const auto first = cache.get_file(a, 262144);
  EXPECT_EQ(cache.encode_count(), 1u);
  EXPECT_EQ(cache.get_file(a, 262144).get(), first.get());       // hit
  EXPECT_EQ(cache.get_file(a_copy, 262144).get(), first.get());  // same content, other path
  EXPECT_EQ(cache.encode_count(), 1u);
  const auto bigger = cache.get_file(a, 1048576);  // other budget: encoded again
  EXPECT_EQ(cache.encode_count(), 2u);
  EXPECT_NE(bigger->jpeg_sha256, first->jpeg_sha256);
  EXPECT_EQ(bigger->source_sha256, first->source_sha256);
  cache.get_file(b, 262144);
  EXPECT_EQ(cache.encode_count(), 3u);
  EXPECT_EQ(cache.size(), 3u);
}

TEST(VlmImage, CacheEncodesOnceUnderConcurrency) {
  const fs::path dir = testing::temp_dir("vlm_image_concurrent");
  const fs::path a = write_picture(dir, "a.jpg", 1920, 1080);
  const fs::path b = write_picture(dir, "b.jpg", 1280, 720);  // other content
  ImageCache cache;
  std::vector<std::shared_ptr<const EncodedImage>> got(64);
  parallel_for(got.size(), 8, [&](size_t i) { got[i] = cache.get_file(i % 2 ? a : b, 262144); });
  EXPECT_EQ(cache.encode_count(), 2u);
  for (size_t i = 2; i < got.size(); ++i) EXPECT_EQ(got[i].get(), got[i % 2].get());
}

TEST(VlmImage, FailedEncodingIsNotCached) {
  ImageCache cache;
  EXPECT_THROW(cache.get_bytes("not an image", 262144), std::runtime_error);
  EXPECT_THROW(cache.get_bytes("not an image", 262144), std::runtime_error);
  EXPECT_EQ(cache.size(), 0u);
}

TEST(VlmImage, BlankImageIsBlackAndSized) {
  ImageCache cache;
  const auto blank = cache.get_blank(672, 384);
  EXPECT_EQ(cache.get_blank(672, 384).get(), blank.get());
  EXPECT_EQ(blank->source_kind, "blank");
  EXPECT_EQ(blank->source_sha256, "");
  EXPECT_EQ(blank->width, 672);
  EXPECT_EQ(blank->height, 384);
  const auto jpeg = base64_decode(blank->base64());
  ASSERT_TRUE(jpeg.has_value());
  EXPECT_EQ(sha256_hex(*jpeg), blank->jpeg_sha256);
  const cv::Mat back = cv::imdecode(
      cv::Mat(1, static_cast<int>(jpeg->size()), CV_8UC1, const_cast<char*>(jpeg->data())),
      cv::IMREAD_COLOR);
  ASSERT_EQ(back.cols, 672);
  ASSERT_EQ(back.rows, 384);
  double lo = 0, hi = 0;
  cv::minMaxLoc(back.reshape(1), &lo, &hi);
  EXPECT_LE(hi, 1.0);
}

TEST(VlmImage, DataUrlPointerKeepsTheImageAlive) {
  std::shared_ptr<const std::string> url;
  {
    auto img = std::make_shared<const EncodedImage>(encode_blank_image(64, 32));
    url = data_url_of(img);
  }
  EXPECT_EQ(url->rfind("data:image/jpeg;base64,", 0), 0u);
}

TEST(VlmImage, Base64MatchesTheRfcVectorsAndOpenSsl) {
  const std::vector<std::pair<std::string, std::string>> rfc4648{{"", ""},
                                                                 {"f", "Zg=="},
                                                                 {"fo", "Zm8="},
                                                                 {"foo", "Zm9v"},
                                                                 {"foob", "Zm9vYg=="},
                                                                 {"fooba", "Zm9vYmE="},
                                                                 {"foobar", "Zm9vYmFy"}};
  for (const auto& [plain, coded] : rfc4648) {
    EXPECT_EQ(base64_encode(plain), coded);
    EXPECT_EQ(base64_decode(coded), plain);
  }
  uint64_t state = 12345;
  for (size_t n = 0; n < 300; n += 7) {
    std::string bytes(n, '\0');
    for (auto& c : bytes) {
      state = state * 6364136223846793005ULL + 1442695040888963407ULL;
      c = static_cast<char>(state >> 56);
    }
    const std::string coded = base64_encode(bytes);
    std::string reference(4 * ((n + 2) / 3) + 1, '\0');
    const int len =
        EVP_EncodeBlock(reinterpret_cast<unsigned char*>(reference.data()),
                        reinterpret_cast<const unsigned char*>(bytes.data()), static_cast<int>(n));
    reference.resize(static_cast<size_t>(len));
    EXPECT_EQ(coded, reference) << n;
    EXPECT_EQ(base64_decode(coded), bytes) << n;
  }
  EXPECT_FALSE(base64_decode("Zm9").has_value());
  EXPECT_FALSE(base64_decode("Zm=v").has_value());
  EXPECT_FALSE(base64_decode("Zg==Zg==").has_value());
  EXPECT_FALSE(base64_decode("Zm9v\n").has_value());
  EXPECT_FALSE(base64_decode("Z!9v").has_value());
  EXPECT_EQ(base64_encode("foobar", "data:image/jpeg;base64,"), "data:image/jpeg;base64,Zm9vYmFy");
  EXPECT_EQ(base64_encode("", "data:,"), "data:,");
}

TEST(VlmImage, AFileIsReadWhole) {
  const fs::path dir = testing::temp_dir("vlm_image_read");
  std::string bytes(3 << 20, '\0');
  uint64_t state = 7;
  for (auto& c : bytes) {
    state = state * 6364136223846793005ULL + 1442695040888963407ULL;
    c = static_cast<char>(state >> 56);
  }
  std::ofstream(dir / "big.bin", std::ios::binary).write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  std::ofstream(dir / "empty.bin", std::ios::binary).flush();
  EXPECT_EQ(read_file_bytes(dir / "big.bin"), bytes);
  EXPECT_EQ(read_file_bytes(dir / "empty.bin"), "");
  EXPECT_THROW(read_file_bytes(dir / "missing.bin"), std::runtime_error);
  if (fs::exists("/proc/self/status")) {  // a size of 0 and bytes to read all the same
    EXPECT_NE(read_file_bytes("/proc/self/status").find("Name:"), std::string::npos);
  }
}

}  // namespace
}  // namespace covlm::vlm
