// Uploading an 8-bit BGR image as an RGB texture of the current GL context: the offscreen
// sheets and the review window share it, so the two show an image the same way.
#pragma once

#include <opencv2/core.hpp>

namespace covlm::review {

// A new texture (linear filtering, clamped edges) holding `bgr` (CV_8UC3, any row stride);
// the caller owns it (glDeleteTextures). Returns the GL name.
unsigned upload_bgr_texture(const cv::Mat& bgr);

}  // namespace covlm::review
