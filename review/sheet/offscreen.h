// Review sheets rendered without a window: an EGL context on Mesa (surfaceless platform, so no
// X server; llvmpipe does the rasterising), desktop OpenGL 3.3 core (what Debian's libimgui
// OpenGL3 backend is built for), an FBO the size of the sheet, ImGui drawing draw_sheet, and
// glReadPixels. One renderer holds one context and is reused for many sheets; images are
// uploaded once per caller-supplied key and shared by every sheet that shows them.
#pragma once

#include <cstdint>
#include <filesystem>
#include <memory>
#include <stdexcept>
#include <string>

#include <opencv2/core.hpp>

#include "review/sheet/sheet.h"

namespace covlm::review {

// No EGL display could be opened and initialised (no Mesa EGL, no GPU and no software driver):
// the environment lacks offscreen rendering, as opposed to a renderer bug. Tests skip on it.
class EglUnavailable : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct OffscreenOptions {
  int width = 1600, height = 900;
  // Textures kept, least recently used dropped first: two per frame, so 8 covers a few frames
  // rendered interleaved without growing over a whole run.
  size_t texture_cache_capacity = 8;
  bool load_fonts = true;  // DejaVu Sans if installed; ImGui's built-in font otherwise
};

struct OffscreenStats {
  uint64_t sheets = 0;           // render() calls completed
  uint64_t texture_uploads = 0;  // images uploaded (a cache hit does not count)
  uint64_t cache_hits = 0;
};

// Not thread-safe: use one renderer per thread. Each call makes its own context current.
class OffscreenRenderer {
 public:
  // Throws EglUnavailable when there is no usable EGL display, std::runtime_error naming the
  // failing EGL/GL call and its error code for anything else.
  explicit OffscreenRenderer(const OffscreenOptions& options = {});
  ~OffscreenRenderer();
  OffscreenRenderer(const OffscreenRenderer&) = delete;
  OffscreenRenderer& operator=(const OffscreenRenderer&) = delete;

  // The sheet as 8-bit BGR, options.width columns by at least options.height rows: a sheet whose
  // text or catalog does not fit the page grows taller (sheet_height_for), never cut off. The
  // output depends only on `data` (each sheet is laid out twice, so nothing carries over).
  // The Mat is the caller's: its buffer is reused for a later sheet only once the caller has
  // let go of it, so holding (or queueing to a SheetPngWriter) a sheet is safe.
  cv::Mat render(const SheetData& data);
  // render() then cv::imwrite in this thread (format from the extension; PNG as named);
  // throws std::runtime_error if the file cannot be written. For throughput, pass render()'s
  // result to a SheetPngWriter instead: encoding costs more than rendering.
  void render_png(const SheetData& data, const std::filesystem::path& path);

  void clear_texture_cache();
  const OffscreenStats& stats() const;
  const OffscreenOptions& options() const;
  std::string gl_renderer() const;  // GL_RENDERER and GL_VERSION, e.g. "llvmpipe ... | 4.5 ..."

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace covlm::review
