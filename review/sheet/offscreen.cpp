#include "review/sheet/offscreen.h"

// EGL without X11: EGLNativeDisplayType becomes void* and Xlib's macros stay out.
#define EGL_NO_X11
#include <EGL/egl.h>
#include <EGL/eglext.h>
// Our own GL calls go through libOpenGL (glvnd); the ImGui backend loads its own pointers
// (imgl3w, from libGL.so.1). Both dispatch to whichever context EGL made current.
#define GL_GLEXT_PROTOTYPES
#include <GL/glcorearb.h>

#include <backends/imgui_impl_opengl3.h>
#include <imgui.h>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cstdio>
#include <map>
#include <mutex>
#include <string_view>
#include <utility>
#include <vector>

#include "review/sheet/gl_texture.h"

namespace covlm::review {
namespace {

std::string hex(unsigned v) {
  char buf[16];
  std::snprintf(buf, sizeof buf, "0x%04X", v);
  return buf;
}

std::string egl_error_text(EGLint e) {
  const char* name = "unknown EGL error";
  switch (e) {
    case EGL_SUCCESS: name = "EGL_SUCCESS"; break;
    case EGL_NOT_INITIALIZED: name = "EGL_NOT_INITIALIZED"; break;
    case EGL_BAD_ACCESS: name = "EGL_BAD_ACCESS"; break;
    case EGL_BAD_ALLOC: name = "EGL_BAD_ALLOC"; break;
    case EGL_BAD_ATTRIBUTE: name = "EGL_BAD_ATTRIBUTE"; break;
    case EGL_BAD_CONFIG: name = "EGL_BAD_CONFIG"; break;
    case EGL_BAD_CONTEXT: name = "EGL_BAD_CONTEXT"; break;
    case EGL_BAD_CURRENT_SURFACE: name = "EGL_BAD_CURRENT_SURFACE"; break;
    case EGL_BAD_DISPLAY: name = "EGL_BAD_DISPLAY"; break;
    case EGL_BAD_MATCH: name = "EGL_BAD_MATCH"; break;
    case EGL_BAD_NATIVE_PIXMAP: name = "EGL_BAD_NATIVE_PIXMAP"; break;
    case EGL_BAD_NATIVE_WINDOW: name = "EGL_BAD_NATIVE_WINDOW"; break;
    case EGL_BAD_PARAMETER: name = "EGL_BAD_PARAMETER"; break;
    case EGL_BAD_SURFACE: name = "EGL_BAD_SURFACE"; break;
    case EGL_CONTEXT_LOST: name = "EGL_CONTEXT_LOST"; break;
    default: break;
  }
  return std::string(name) + " (" + hex(static_cast<unsigned>(e)) + ")";
}

[[noreturn]] void throw_egl(const std::string& call) {
  throw std::runtime_error(call + " failed: " + egl_error_text(eglGetError()));
}

std::string gl_error_text(GLenum e) {
  const char* name = "unknown GL error";
  switch (e) {
    case GL_INVALID_ENUM: name = "GL_INVALID_ENUM"; break;
    case GL_INVALID_VALUE: name = "GL_INVALID_VALUE"; break;
    case GL_INVALID_OPERATION: name = "GL_INVALID_OPERATION"; break;
    case GL_INVALID_FRAMEBUFFER_OPERATION: name = "GL_INVALID_FRAMEBUFFER_OPERATION"; break;
    case GL_OUT_OF_MEMORY: name = "GL_OUT_OF_MEMORY"; break;
    default: break;
  }
  return std::string(name) + " (" + hex(e) + ")";
}

// Throws naming `call` if GL recorded an error since the last check.
void check_gl(const char* call) {
  const GLenum e = glGetError();
  if (e == GL_NO_ERROR) return;
  while (glGetError() != GL_NO_ERROR) {
  }
  throw std::runtime_error(std::string(call) + " failed: " + gl_error_text(e));
}

bool has_extension(const char* list, std::string_view name) {
  if (list == nullptr) return false;
  std::string_view rest(list);
  while (!rest.empty()) {
    const size_t end = std::min(rest.find(' '), rest.size());
    if (rest.substr(0, end) == name) return true;
    rest.remove_prefix(std::min(end + 1, rest.size()));
  }
  return false;
}

// EGL displays are process-wide: two renderers get the same one, so it is terminated only
// when the last renderer using it goes.
std::mutex g_display_mutex;
std::map<EGLDisplay, int> g_display_users;

void retain_display(EGLDisplay d) {
  std::lock_guard<std::mutex> lock(g_display_mutex);
  ++g_display_users[d];
}

void release_display(EGLDisplay d) {
  std::lock_guard<std::mutex> lock(g_display_mutex);
  if (--g_display_users[d] > 0) return;
  g_display_users.erase(d);
  eglTerminate(d);
}

// Surfaceless Mesa first (needs no X server or render node); the default display (which
// Mesa also resolves to a headless platform when nothing else is there) as the fallback.
EGLDisplay open_display() {
  std::string tried;
  EGLint major = 0, minor = 0;
  const char* client = eglQueryString(EGL_NO_DISPLAY, EGL_EXTENSIONS);
  if (has_extension(client, "EGL_MESA_platform_surfaceless")) {
    EGLDisplay d = eglGetPlatformDisplay(EGL_PLATFORM_SURFACELESS_MESA, nullptr, nullptr);
    if (d == EGL_NO_DISPLAY)
      tried = "eglGetPlatformDisplay(EGL_PLATFORM_SURFACELESS_MESA) failed: " +
              egl_error_text(eglGetError());
    else if (eglInitialize(d, &major, &minor) == EGL_TRUE)
      return d;
    else
      tried = "eglInitialize(surfaceless display) failed: " + egl_error_text(eglGetError());
  } else {
    tried = "EGL_MESA_platform_surfaceless not offered";
  }
  EGLDisplay d = eglGetDisplay(EGL_DEFAULT_DISPLAY);
  if (d == EGL_NO_DISPLAY)
    tried += "; eglGetDisplay(EGL_DEFAULT_DISPLAY) failed: " + egl_error_text(eglGetError());
  else if (eglInitialize(d, &major, &minor) == EGL_TRUE)
    return d;
  else
    tried += "; eglInitialize(default display) failed: " + egl_error_text(eglGetError());
  throw EglUnavailable("no EGL display for offscreen rendering: " + tried);
}

// One EGL display, config and desktop GL 3.3 core context (plus a 1x1 pbuffer where the
// display cannot make a context current without a surface). Rendering goes to our FBO.
class EglContext {
 public:
  EglContext() {
    display_ = open_display();
    retain_display(display_);
    try {
      create();
    } catch (...) {
      destroy();
      throw;
    }
  }
  ~EglContext() { destroy(); }
  EglContext(const EglContext&) = delete;
  EglContext& operator=(const EglContext&) = delete;

  void make_current() const {
    // The bound API is per thread; a renderer may be used from a thread other than its maker.
    if (eglBindAPI(EGL_OPENGL_API) != EGL_TRUE) throw_egl("eglBindAPI(EGL_OPENGL_API)");
    if (eglGetCurrentContext() == context_) return;
    if (eglMakeCurrent(display_, surface_, surface_, context_) != EGL_TRUE)
      throw_egl("eglMakeCurrent");
  }

 private:
  void create() {
    if (eglBindAPI(EGL_OPENGL_API) != EGL_TRUE) throw_egl("eglBindAPI(EGL_OPENGL_API)");
    const EGLint config_attribs[] = {EGL_SURFACE_TYPE,
                                     EGL_PBUFFER_BIT,
                                     EGL_RED_SIZE,
                                     8,
                                     EGL_GREEN_SIZE,
                                     8,
                                     EGL_BLUE_SIZE,
                                     8,
                                     EGL_ALPHA_SIZE,
                                     8,
                                     EGL_RENDERABLE_TYPE,
                                     EGL_OPENGL_BIT,
                                     EGL_NONE};
    EGLConfig config = nullptr;
    EGLint count = 0;
    if (eglChooseConfig(display_, config_attribs, &config, 1, &count) != EGL_TRUE)
      throw_egl("eglChooseConfig");
    if (count == 0)
      throw std::runtime_error("eglChooseConfig found no RGBA8 pbuffer config for OpenGL");
    const EGLint context_attribs[] = {EGL_CONTEXT_MAJOR_VERSION,
                                      3,
                                      EGL_CONTEXT_MINOR_VERSION,
                                      3,
                                      EGL_CONTEXT_OPENGL_PROFILE_MASK,
                                      EGL_CONTEXT_OPENGL_CORE_PROFILE_BIT,
                                      EGL_NONE};
    context_ = eglCreateContext(display_, config, EGL_NO_CONTEXT, context_attribs);
    if (context_ == EGL_NO_CONTEXT) throw_egl("eglCreateContext(OpenGL 3.3 core)");
    const char* ext = eglQueryString(display_, EGL_EXTENSIONS);
    if (!has_extension(ext, "EGL_KHR_surfaceless_context")) {
      const EGLint pbuffer_attribs[] = {EGL_WIDTH, 1, EGL_HEIGHT, 1, EGL_NONE};
      surface_ = eglCreatePbufferSurface(display_, config, pbuffer_attribs);
      if (surface_ == EGL_NO_SURFACE) throw_egl("eglCreatePbufferSurface");
    }
    make_current();
  }

  void destroy() {
    if (eglGetCurrentContext() == context_ && context_ != EGL_NO_CONTEXT)
      eglMakeCurrent(display_, EGL_NO_SURFACE, EGL_NO_SURFACE, EGL_NO_CONTEXT);
    if (surface_ != EGL_NO_SURFACE) eglDestroySurface(display_, surface_);
    if (context_ != EGL_NO_CONTEXT) eglDestroyContext(display_, context_);
    surface_ = EGL_NO_SURFACE;
    context_ = EGL_NO_CONTEXT;
    release_display(display_);
  }

  EGLDisplay display_ = EGL_NO_DISPLAY;
  EGLContext context_ = EGL_NO_CONTEXT;
  EGLSurface surface_ = EGL_NO_SURFACE;
};

// A GL object name deleted with its glDelete* function (the context must be current).
using DeleteNames = void (*)(GLsizei, const GLuint*);
template <DeleteNames Delete>
class GlName {
 public:
  GlName() = default;
  explicit GlName(GLuint id) : id_(id) {}
  ~GlName() { reset(); }
  GlName(GlName&& o) noexcept : id_(std::exchange(o.id_, 0)) {}
  GlName& operator=(GlName&& o) noexcept {
    if (this != &o) {
      reset();
      id_ = std::exchange(o.id_, 0);
    }
    return *this;
  }
  GLuint get() const { return id_; }
  void reset() {
    if (id_ != 0) Delete(1, &id_);
    id_ = 0;
  }

 private:
  GLuint id_ = 0;
};
using GlTexture = GlName<glDeleteTextures>;
using GlFramebuffer = GlName<glDeleteFramebuffers>;
using GlRenderbuffer = GlName<glDeleteRenderbuffers>;

// An FBO with one RGBA8 colour renderbuffer, the sheet's size.
struct Framebuffer {
  GlFramebuffer fbo;
  GlRenderbuffer colour;

  Framebuffer(int width, int height) {
    GLuint id = 0;
    glGenRenderbuffers(1, &id);
    colour = GlRenderbuffer(id);
    glBindRenderbuffer(GL_RENDERBUFFER, id);
    glRenderbufferStorage(GL_RENDERBUFFER, GL_RGBA8, width, height);
    check_gl("glRenderbufferStorage(GL_RGBA8)");
    glGenFramebuffers(1, &id);
    fbo = GlFramebuffer(id);
    glBindFramebuffer(GL_FRAMEBUFFER, id);
    glFramebufferRenderbuffer(GL_FRAMEBUFFER, GL_COLOR_ATTACHMENT0, GL_RENDERBUFFER, colour.get());
    const GLenum status = glCheckFramebufferStatus(GL_FRAMEBUFFER);
    if (status != GL_FRAMEBUFFER_COMPLETE)
      throw std::runtime_error("glCheckFramebufferStatus: framebuffer incomplete (" + hex(status) +
                               ")");
    check_gl("glFramebufferRenderbuffer");
  }
};

// One ImGui context with the OpenGL3 backend, made current by every call that uses it.
class ImGuiSession {
 public:
  explicit ImGuiSession(bool load_fonts) {
    IMGUI_CHECKVERSION();
    context_ = ImGui::CreateContext();
    // CreateContext makes the new context current only when none is: a second renderer would
    // otherwise set up the first one's context.
    ImGui::SetCurrentContext(context_);
    ImGuiIO& io = ImGui::GetIO();
    io.IniFilename = nullptr;  // no imgui.ini beside the sheets
    io.LogFilename = nullptr;
    apply_sheet_style(ImGui::GetStyle());
    if (load_fonts) bold_ = add_sheet_fonts(*io.Fonts);
    // The backend compiles its shaders here and loads GL through libGL.so.1 (imgl3w).
    if (!ImGui_ImplOpenGL3_Init("#version 330 core")) {
      ImGui::DestroyContext(context_);
      throw std::runtime_error(
          "ImGui_ImplOpenGL3_Init failed (its loader needs libGL.so.1 and GL 3.3)");
    }
  }
  ~ImGuiSession() {
    ImGui::SetCurrentContext(context_);
    ImGui_ImplOpenGL3_Shutdown();
    ImGui::DestroyContext(context_);
  }
  ImGuiSession(const ImGuiSession&) = delete;
  ImGuiSession& operator=(const ImGuiSession&) = delete;

  void make_current() const { ImGui::SetCurrentContext(context_); }
  ImFont* bold() const { return bold_; }

 private:
  ImGuiContext* context_ = nullptr;
  ImFont* bold_ = nullptr;
};

struct CachedTexture {
  std::string key;
  GlTexture texture;
  int image_width = 0, image_height = 0;  // the source image's size (boxes use its pixels)
  uint64_t last_used = 0;
};

// 8-bit BGR, whatever the caller gave (grey and BGRA are converted; other depths refused).
cv::Mat as_bgr8(const cv::Mat& image) {
  if (image.depth() != CV_8U)
    throw std::invalid_argument("sheet images must be 8-bit (got depth " +
                                std::to_string(image.depth()) + ")");
  cv::Mat bgr;
  switch (image.channels()) {
    case 3: return image;
    case 1: cv::cvtColor(image, bgr, cv::COLOR_GRAY2BGR); return bgr;
    case 4: cv::cvtColor(image, bgr, cv::COLOR_BGRA2BGR); return bgr;
    default:
      throw std::invalid_argument("sheet images must have 1, 3 or 4 channels (got " +
                                  std::to_string(image.channels()) + ")");
  }
}

}  // namespace

struct OffscreenRenderer::Impl {
  OffscreenOptions options;
  SheetLayout layout;
  // Declaration order is teardown order reversed: textures and ImGui before the FBO, all of
  // them before the context they live in.
  EglContext egl;
  Framebuffer framebuffer;
  int framebuffer_height = 0;  // rows; sheets grown taller get a new framebuffer
  ImGuiSession imgui;
  std::vector<CachedTexture> cache;
  OffscreenStats stats;
  uint64_t clock = 0;
  cv::Mat readback;  // BGRA as glReadPixels leaves it, bottom row first
  cv::Mat output;    // the last sheet, BGR top-down; shared with the caller

  explicit Impl(const OffscreenOptions& o)
      : options(o),
        layout(sheet_layout(ImVec2(static_cast<float>(o.width), static_cast<float>(o.height)))),
        egl(),
        framebuffer(o.width, o.height),
        framebuffer_height(o.height),
        imgui(o.load_fonts),
        readback(o.height, o.width, CV_8UC4) {}

  ~Impl() {
    try {
      egl.make_current();
    } catch (...) {
      // Nothing better to do in a destructor; GL names are then leaked with the context.
    }
    cache.clear();
  }

  // Uploads the image at most at its panel's size: the sheet never shows more pixels, the
  // upload and sampling get cheaper, and INTER_AREA downscales better than GL_LINEAR does.
  GlTexture upload(const cv::Mat& image) {
    cv::Mat bgr = as_bgr8(image);
    const SheetRect fit = letterbox(layout.ego_area, bgr.cols, bgr.rows);
    const int w = static_cast<int>(fit.width()), h = static_cast<int>(fit.height());
    if (w > 0 && h > 0 && (bgr.cols > w || bgr.rows > h)) {
      cv::Mat small;
      cv::resize(bgr, small, cv::Size(w, h), 0, 0, cv::INTER_AREA);
      bgr = small;
    }
    GlTexture texture(upload_bgr_texture(bgr));
    check_gl("glTexImage2D(sheet image)");
    ++stats.texture_uploads;
    return texture;
  }

  static SheetTexture sheet_texture(const GlTexture& t, int width, int height) {
    SheetTexture s;
    s.id = reinterpret_cast<ImTextureID>(static_cast<intptr_t>(t.get()));
    s.width = width;
    s.height = height;
    return s;
  }

  SheetTexture texture_for(const SheetImage& image, std::vector<GlTexture>& uncached) {
    if (image.bgr.empty()) return {};
    const int w = image.bgr.cols, h = image.bgr.rows;
    if (image.key.empty() || options.texture_cache_capacity == 0) {
      uncached.push_back(upload(image.bgr));
      return sheet_texture(uncached.back(), w, h);
    }
    for (CachedTexture& c : cache) {
      // A key reused for an image of another size is a different image: upload it again.
      if (c.key != image.key || c.image_width != w || c.image_height != h) continue;
      c.last_used = clock;
      ++stats.cache_hits;
      return sheet_texture(c.texture, w, h);
    }
    std::erase_if(cache, [&](const CachedTexture& c) { return c.key == image.key; });
    cache.push_back({image.key, upload(image.bgr), w, h, clock});
    return sheet_texture(cache.back().texture, w, h);
  }

  // After the sheet is drawn, so a texture is never dropped while the sheet still uses it.
  void evict() {
    while (cache.size() > options.texture_cache_capacity) {
      auto oldest = std::min_element(cache.begin(), cache.end(), [](const auto& a, const auto& b) {
        return a.last_used < b.last_used;
      });
      cache.erase(oldest);
    }
  }

  cv::Mat render(const SheetData& data) {
    egl.make_current();
    imgui.make_current();
    ++clock;
    std::vector<GlTexture> uncached;
    SheetTextures textures;
    textures.ego = texture_for(data.ego, uncached);
    textures.roadside = texture_for(data.roadside, uncached);
    textures.bold = imgui.bold();

    const ImVec2 page(static_cast<float>(options.width), static_cast<float>(options.height));
    ImGuiIO& io = ImGui::GetIO();
    // Laid out twice: the first pass, on the page, measures the text and catalog panels (and
    // leaves nothing of the last sheet in ImGui's state); the second draws a sheet grown to
    // hold them, so no row or line is ever cut off.
    SheetDrawOptions draw;
    draw.page_height = page.y;
    SheetContentHeights content;
    ImVec2 size = page;
    for (int pass = 0; pass < 2; ++pass) {
      ImGui_ImplOpenGL3_NewFrame();
      io.DisplaySize = size;
      io.DisplayFramebufferScale = ImVec2(1, 1);
      io.DeltaTime = 1.0f / 60;
      ImGui::NewFrame();
      draw_sheet(data, textures, size, draw, pass == 0 ? &content : nullptr);
      ImGui::Render();
      if (pass == 0) size.y = sheet_height_for(page, content);
    }
    const int width = options.width, height = static_cast<int>(size.y);
    if (height > framebuffer_height) {
      // Grown in steps, so a run of slightly different heights reallocates rarely.
      framebuffer_height = (height + 255) / 256 * 256;
      framebuffer = Framebuffer(width, framebuffer_height);
    }
    if (readback.rows != height) readback = cv::Mat(height, width, CV_8UC4);

    glBindFramebuffer(GL_FRAMEBUFFER, framebuffer.fbo.get());
    glViewport(0, 0, width, height);
    glClearColor(1, 1, 1, 1);
    glClear(GL_COLOR_BUFFER_BIT);
    ImGui_ImplOpenGL3_RenderDrawData(ImGui::GetDrawData());
    check_gl("ImGui_ImplOpenGL3_RenderDrawData");

    glPixelStorei(GL_PACK_ALIGNMENT, 4);
    glReadPixels(0, 0, width, height, GL_BGRA, GL_UNSIGNED_BYTE, readback.data);
    check_gl("glReadPixels");
    // A new buffer only while the caller still holds the previous sheet (or it has another
    // height): first touches of a fresh 4-6 MB buffer (page faults) cost more than the readback.
    if (output.u == nullptr || output.u->refcount > 1 || output.rows != height)
      output = cv::Mat(height, width, CV_8UC3);
    for (int y = 0; y < height; ++y) {
      cv::Mat row = output.row(height - 1 - y);  // GL's rows run bottom-up
      cv::cvtColor(readback.row(y), row, cv::COLOR_BGRA2BGR);
    }
    uncached.clear();
    evict();
    ++stats.sheets;
    return output;
  }
};

OffscreenRenderer::OffscreenRenderer(const OffscreenOptions& options) {
  if (options.width <= 0 || options.height <= 0)
    throw std::invalid_argument("OffscreenRenderer: width and height must be positive");
  impl_ = std::make_unique<Impl>(options);
}

OffscreenRenderer::~OffscreenRenderer() = default;

cv::Mat OffscreenRenderer::render(const SheetData& data) { return impl_->render(data); }

void OffscreenRenderer::render_png(const SheetData& data, const std::filesystem::path& path) {
  const cv::Mat sheet = render(data);
  bool written = false;
  try {
    written = cv::imwrite(path.string(), sheet);
  } catch (const cv::Exception& e) {
    throw std::runtime_error("cannot write sheet " + path.string() + ": " + e.what());
  }
  if (!written) throw std::runtime_error("cannot write sheet " + path.string());
}

void OffscreenRenderer::clear_texture_cache() {
  impl_->egl.make_current();
  impl_->cache.clear();
}

const OffscreenStats& OffscreenRenderer::stats() const { return impl_->stats; }

const OffscreenOptions& OffscreenRenderer::options() const { return impl_->options; }

std::string OffscreenRenderer::gl_renderer() const {
  impl_->egl.make_current();
  auto str = [](GLenum name) {
    const GLubyte* s = glGetString(name);
    return s ? std::string(reinterpret_cast<const char*>(s)) : std::string("?");
  };
  return str(GL_RENDERER) + " | " + str(GL_VERSION);
}

}  // namespace covlm::review
