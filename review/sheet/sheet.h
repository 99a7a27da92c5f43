// The review sheet: everything a reviewer needs to judge one item (the paired ego and roadside
// images with the referenced objects' boxes, the annotation text, its rule-computed fields and
// check results, the object catalog) drawn by one Dear ImGui function. The review window (GLFW)
// and the offscreen renderer (EGL) both call draw_sheet, so a PNG sheet and the window show the
// same thing. No database here: callers fill SheetData.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <imgui.h>
#include <opencv2/core.hpp>

namespace covlm::review {

// Which side sees an object (rules-v1 "L1 object evidence"; the builder's SourceView without
// Unmatched, which never has a box). Drawn in the paper's colours.
enum class BoxSource : uint8_t { Both, EgoOnly, InfraOnly };
const char* box_source_name(BoxSource s);  // both, ego_only, infra_only
ImU32 box_source_colour(BoxSource s);      // green, blue, orange (paper: bothGreen, egoBlue, ...)

struct SheetBox {
  cv::Rect2f rect;                   // image pixels; used when polygon is empty
  std::vector<cv::Point2f> polygon;  // image pixels, closed outline (e.g. a projected 3D box)
  std::string label;                 // drawn on a tab in the box's colour
  BoxSource source = BoxSource::Both;
};

struct SheetImage {
  cv::Mat bgr;  // decoded 8-bit BGR; empty draws the "image missing" placeholder
  // Why there is no picture ("missing: PATH", "unreadable: PATH (truncated JPEG)"), written on
  // the placeholder; empty with an empty bgr says just "image missing".
  std::string problem;
  // Names the image's content (a path, a hash) so a host can upload it once for all the sheets
  // that show it; empty means "do not cache".
  std::string key;
  std::vector<SheetBox> boxes;
};

struct SheetTextBlock {
  std::string heading;  // e.g. "Scene description", "Answer"
  std::string body;     // wrapped to the panel width
};

struct SheetField {
  std::string key, value;  // a rule-computed field, kept apart from drafted text
};

struct SheetCheck {
  std::string name;
  bool passed = true;
  std::string message;  // failures are drawn in red
};

struct SheetObjectRow {
  std::string id;  // token or track id
  std::string category;
  double distance_m = 0;
  std::string position;  // position bin: front, front_left, ...
  BoxSource source = BoxSource::Both;
  std::string motion;
  bool queried = false;  // the item refers to it: listed first and highlighted
  // Its neutral token in the annotated views (O#), so the reviewer can find the released id's
  // object in what the model was shown; empty when the sheet has no such views.
  std::string view_token = {};
};

// One line of an item's history: a version (who made it and how) or a decision (reviewer,
// time, verdict, categories, note); a retracted decision stays, drawn struck through.
struct SheetHistoryEntry {
  std::string text;
  bool retracted = false;
};

struct SheetData {
  std::string item_id;  // e.g. val_003446/L3/rel_distance_2
  std::string layer;    // L2, L3, L4
  std::string status;   // pending, pass, reject, ...
  SheetImage ego;
  SheetImage roadside;
  std::vector<SheetTextBlock> text;
  std::vector<SheetField> fields;
  std::vector<SheetCheck> checks;
  std::vector<SheetObjectRow> objects;
  std::vector<SheetHistoryEntry> history;  // drawn under the annotation text
  std::string footer;  // progress line, e.g. "item 12 / 340 | reviewer ana | 9 pass, 2 reject"
};

// What the host prepared for draw_sheet: textures holding the two images, and fonts.
struct SheetTexture {
  ImTextureID id = nullptr;  // null draws the placeholder
  // Size of the source image, the pixel space of its boxes (the texture itself may be smaller).
  int width = 0, height = 0;
  // The part of the image shown (the window's zoom): texture coordinates, 0-1.
  ImVec2 uv0{0, 0}, uv1{1, 1};
};

struct SheetTextures {
  SheetTexture ego, roadside;
  ImFont* bold = nullptr;  // headings and the title; null uses the current font
};

// An axis-aligned rectangle in sheet pixels (ImGui's ImRect lives in imgui_internal.h).
struct SheetRect {
  ImVec2 min, max;
  float width() const { return max.x - min.x; }
  float height() const { return max.y - min.y; }
};

// Where draw_sheet puts things for a sheet of `size` pixels. Public so that hosts can size
// textures to the panels and tests can find the panels in a rendered sheet.
struct SheetLayout {
  SheetRect title;
  SheetRect ego_caption, roadside_caption;
  SheetRect ego_area, roadside_area;  // image panels; the picture is letterboxed inside
  SheetRect text_panel;               // annotation text blocks (below the ego panel)
  SheetRect details_panel;            // fields, checks, catalog (below the roadside panel)
  SheetRect footer;
};
// `page_height` (0: size.y) sizes the image panels; a sheet grown taller than its page keeps
// the page's images and gives the extra height to the text and details panels.
SheetLayout sheet_layout(ImVec2 size, float page_height = 0);

// The smallest sheet (and review window) on which every column and label stays readable; the
// offscreen run and the window refuse anything smaller with sheet_size_problem's message.
inline constexpr int kMinSheetWidth = 1280, kMinSheetHeight = 720;
std::string sheet_size_problem(int width, int height);  // "" when the size is readable

// How draw_sheet treats content taller than its panel.
struct SheetDrawOptions {
  float page_height = 0;  // see sheet_layout
  // The window: the text and details panels scroll (with a scrollbar) when their content is
  // taller. Offscreen sheets instead grow to fit (sheet_height_for).
  bool scroll_panels = false;
};

// The height the content of the two text panels took in the last draw_sheet.
struct SheetContentHeights {
  float text = 0, details = 0;
};

// The sheet height at which nothing is cut off: the page, grown by the taller panel's overflow.
float sheet_height_for(ImVec2 page, const SheetContentHeights& content);

// The largest rectangle of the image's aspect centred in `area`, on whole pixels (so a texture
// of exactly that size is sampled one texel per pixel).
SheetRect letterbox(const SheetRect& area, int image_width, int image_height);

// Sheet look (light, as the paper's figures; square corners) applied to an ImGui style.
void apply_sheet_style(ImGuiStyle& style);

// Adds the sheet fonts to `atlas` before it is built: DejaVu Sans 16 px as the default font
// and DejaVu Sans Bold, returned for SheetTextures::bold; ImGui's built-in font (and null) if
// the DejaVu files are absent.
ImFont* add_sheet_fonts(ImFontAtlas& atlas);

// Text longer than this is cut for display (a sheet or window draws each text in one call, and
// a call's vertices must stay within Dear ImGui's 16-bit indices: 4 per character).
inline constexpr size_t kSheetTextMaxChars = 4000;
// `s` when it has at most max_chars characters, else its first max_chars characters and a
// marker saying how many more there are ("… [123,456 more characters not shown]").
std::string sheet_text(const std::string& s, size_t max_chars = kSheetTextMaxChars);

// Draws the sheet into the current ImGui frame as one undecorated window covering (0,0)-size.
// `measured` (optional) receives the content heights of the text and details panels.
void draw_sheet(const SheetData& data, const SheetTextures& textures, ImVec2 size,
                const SheetDrawOptions& options = {}, SheetContentHeights* measured = nullptr);

}  // namespace covlm::review
