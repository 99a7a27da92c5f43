#include "review/sheet/sheet.h"

#include "builder/geometry/label_placement.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cfloat>
#include <filesystem>
#include <optional>

namespace covlm::review {
namespace {

constexpr ImU32 rgb(unsigned r, unsigned g, unsigned b) {
  return (r << IM_COL32_R_SHIFT) | (g << IM_COL32_G_SHIFT) | (b << IM_COL32_B_SHIFT) |
         (255u << IM_COL32_A_SHIFT);
}

// The paper's colours (covlm-bench.tex: bothGreen, egoBlue, infraOrange, benchRed, benchGreen).
constexpr ImU32 kBothGreen = rgb(77, 175, 74);
constexpr ImU32 kEgoBlue = rgb(55, 126, 184);
constexpr ImU32 kInfraOrange = rgb(255, 127, 0);
constexpr ImU32 kFailRed = rgb(192, 0, 0);
constexpr ImU32 kPassGreen = rgb(0, 130, 60);  // benchGreen darkened to read as text on white
constexpr ImU32 kPendingAmber = rgb(180, 110, 0);
constexpr ImU32 kMuted = rgb(100, 106, 120);
constexpr ImU32 kPanelBg = rgb(222, 224, 228);  // letterbox bars and the missing-image panel
constexpr ImU32 kRule = rgb(200, 203, 208);

// Layout constants, in pixels at the 16 px sheet font.
constexpr float kMargin = 6;
constexpr float kTitleH = 28;
constexpr float kCaptionH = 22;
constexpr float kFooterH = 24;
constexpr float kBoxThickness = 2;

ImVec4 to_vec4(ImU32 c) { return ImGui::ColorConvertU32ToFloat4(c); }

void push_font(ImFont* font) { ImGui::PushFont(font ? font : ImGui::GetFont()); }

void text_coloured(ImU32 colour, const std::string& text) {
  const std::string s = sheet_text(text);
  ImGui::PushStyleColor(ImGuiCol_Text, to_vec4(colour));
  ImGui::TextUnformatted(s.c_str(), s.c_str() + s.size());
  ImGui::PopStyleColor();
}

void text_wrapped(const std::string& text) {
  const std::string s = sheet_text(text);
  ImGui::PushTextWrapPos(0.0f);  // the window's (or table column's) right edge
  ImGui::TextUnformatted(s.c_str(), s.c_str() + s.size());
  ImGui::PopTextWrapPos();
}

void heading(const SheetTextures& t, const std::string& s) {
  push_font(t.bold);
  text_wrapped(s);
  ImGui::PopFont();
}

ImU32 status_colour(const std::string& status) {
  if (status == "pass") return kPassGreen;
  if (status == "reject") return kFailRed;
  return kPendingAmber;
}

// Black or white, whichever reads better on `bg`.
ImU32 label_text_colour(ImU32 bg) {
  const ImVec4 c = to_vec4(bg);
  const float luminance = 0.299f * c.x + 0.587f * c.y + 0.114f * c.z;
  return luminance > 0.55f ? rgb(20, 20, 20) : rgb(255, 255, 255);
}

// Box outlines first, then the labels, each put where it covers no other label
// (builder/geometry/label_placement.h, the placement the annotated views use too).
void draw_boxes(ImDrawList& dl, const SheetRect& picture, const SheetTexture& tex,
                const std::vector<SheetBox>& boxes) {
  // Image pixels to sheet pixels through the shown part (uv0-uv1) of the image.
  const float du = std::max(1e-6f, tex.uv1.x - tex.uv0.x), dv = std::max(1e-6f, tex.uv1.y - tex.uv0.y);
  const float sx = picture.width() / (static_cast<float>(tex.width) * du);
  const float sy = picture.height() / (static_cast<float>(tex.height) * dv);
  const float ox = tex.uv0.x * static_cast<float>(tex.width), oy = tex.uv0.y * static_cast<float>(tex.height);
  auto to_sheet = [&](cv::Point2f p) {
    return ImVec2(picture.min.x + (p.x - ox) * sx, picture.min.y + (p.y - oy) * sy);
  };
  // Boxes partly outside the image stay inside its panel.
  dl.PushClipRect(picture.min, picture.max, true);
  struct Outline {
    ImVec2 lo, hi;
    const SheetBox* box;
  };
  std::vector<Outline> outlines;
  std::vector<ImVec2> points;
  for (const SheetBox& box : boxes) {
    points.clear();
    if (box.polygon.empty()) {
      const cv::Rect2f& r = box.rect;
      for (cv::Point2f p :
           {r.tl(), cv::Point2f(r.x + r.width, r.y), r.br(), cv::Point2f(r.x, r.y + r.height)})
        points.push_back(to_sheet(p));
    } else {
      for (cv::Point2f p : box.polygon) points.push_back(to_sheet(p));
    }
    if (points.size() < 2) continue;
    dl.AddPolyline(points.data(), static_cast<int>(points.size()), box_source_colour(box.source),
                   ImDrawFlags_Closed, kBoxThickness);
    ImVec2 lo = points[0], hi = points[0];
    for (const ImVec2& p : points) {
      lo = ImVec2(std::min(lo.x, p.x), std::min(lo.y, p.y));
      hi = ImVec2(std::max(hi.x, p.x), std::max(hi.y, p.y));
    }
    // A box zoomed out of view keeps its label out of view too.
    const bool visible = hi.x > picture.min.x && lo.x < picture.max.x && hi.y > picture.min.y && lo.y < picture.max.y;
    if (!box.label.empty() && visible) outlines.push_back({lo, hi, &box});
  }
  const ImVec2 pad(3, 1);
  std::vector<placement::LabelRequest> requests;
  for (const Outline& o : outlines) {
    const ImVec2 text = ImGui::CalcTextSize(o.box->label.c_str());
    requests.push_back({{o.lo.x, o.lo.y, o.hi.x, o.hi.y}, text.x + 2 * pad.x, text.y + 2 * pad.y});
  }
  const auto placed =
      placement::place_labels(requests, {picture.min.x, picture.min.y, picture.max.x, picture.max.y});
  // Leader lines before any label, so that no line crosses a label's text.
  for (size_t i = 0; i < outlines.size(); ++i) {
    if (!placed[i] || !placed[i]->leader) continue;
    const placement::Rect& tab = placed[i]->label;
    const ImVec2 from(tab.x0 + 1, tab.y1 < outlines[i].lo.y ? tab.y1 : tab.y0);
    dl.AddLine(from, outlines[i].lo, box_source_colour(outlines[i].box->source), 1.0f);
  }
  for (size_t i = 0; i < outlines.size(); ++i) {
    if (!placed[i]) continue;  // no free place in the picture: better absent than over another label
    const Outline& o = outlines[i];
    const ImU32 colour = box_source_colour(o.box->source);
    const placement::Rect& tab = placed[i]->label;
    dl.AddRectFilled(ImVec2(tab.x0, tab.y0), ImVec2(tab.x1, tab.y1), colour);
    dl.AddText(ImVec2(tab.x0 + pad.x, tab.y0 + pad.y), label_text_colour(colour), o.box->label.c_str());
  }
  dl.PopClipRect();
}

void fill(ImDrawList& dl, float x0, float y0, float x1, float y1, ImU32 colour) {
  if (x1 > x0 && y1 > y0) dl.AddRectFilled(ImVec2(x0, y0), ImVec2(x1, y1), colour);
}

// A labelled placeholder where a picture is missing or unreadable: it must read as "no image",
// never as a grey picture, and say which file.
void draw_placeholder(ImDrawList& dl, const SheetRect& area, const char* side, const SheetImage& image,
                      const SheetTextures& t) {
  fill(dl, area.min.x, area.min.y, area.max.x, area.max.y, kPanelBg);
  dl.AddRect(ImVec2(area.min.x + 1, area.min.y + 1), ImVec2(area.max.x - 1, area.max.y - 1), kFailRed, 0, 0, 2);
  const bool unreadable = image.problem.rfind("unreadable", 0) == 0;
  const std::string title = std::string(side) + (unreadable ? " IMAGE UNREADABLE" : " IMAGE MISSING");
  ImFont* bold = t.bold ? t.bold : ImGui::GetFont();
  const float wrap = std::max(40.0f, area.width() - 24);
  const ImVec2 ts = bold->CalcTextSizeA(bold->FontSize, FLT_MAX, 0, title.c_str());
  const ImVec2 ps = ImGui::GetFont()->CalcTextSizeA(ImGui::GetFontSize(), FLT_MAX, wrap, image.problem.c_str());
  const float top = std::floor(area.min.y + (area.height() - ts.y - 6 - ps.y) / 2);
  dl.AddText(bold, bold->FontSize, ImVec2(std::floor(area.min.x + (area.width() - ts.x) / 2), top), kFailRed,
             title.c_str());
  if (!image.problem.empty())
    dl.AddText(ImGui::GetFont(), ImGui::GetFontSize(), ImVec2(area.min.x + 12, top + ts.y + 6), kMuted,
               image.problem.c_str(), nullptr, wrap);
}

// Covers `area` exactly once: the picture and the letterbox bars around it, never one over the
// other (the software rasteriser pays for every covered pixel; see fill_background).
void draw_image_panel(ImDrawList& dl, const SheetRect& area, const SheetTexture& tex, const SheetImage& image,
                      const char* side, const SheetTextures& t) {
  if (tex.id == nullptr || tex.width <= 0 || tex.height <= 0) {
    draw_placeholder(dl, area, side, image, t);
    return;
  }
  const SheetRect p = letterbox(area, tex.width, tex.height);
  fill(dl, area.min.x, area.min.y, area.max.x, p.min.y, kPanelBg);
  fill(dl, area.min.x, p.max.y, area.max.x, area.max.y, kPanelBg);
  fill(dl, area.min.x, p.min.y, p.min.x, p.max.y, kPanelBg);
  fill(dl, p.max.x, p.min.y, area.max.x, p.max.y, kPanelBg);
  dl.AddImage(tex.id, p.min, p.max, tex.uv0, tex.uv1);
  draw_boxes(dl, p, tex, image.boxes);
}

// The window background everywhere but the two image panels, which paint themselves. Drawing
// the usual full-window background under them would make llvmpipe shade and blend those
// ~700k pixels twice, a third of an offscreen sheet's rasterising time.
void fill_background(ImDrawList& dl, const SheetLayout& L, ImVec2 size) {
  const ImU32 bg = ImGui::GetColorU32(ImGuiCol_WindowBg);
  const float top = std::min(L.ego_area.min.y, L.roadside_area.min.y);
  const float bottom = std::max(L.ego_area.max.y, L.roadside_area.max.y);
  fill(dl, 0, 0, size.x, top, bg);
  fill(dl, 0, bottom, size.x, size.y, bg);
  fill(dl, 0, top, L.ego_area.min.x, bottom, bg);
  fill(dl, L.ego_area.max.x, top, L.roadside_area.min.x, bottom, bg);
  fill(dl, L.roadside_area.max.x, top, size.x, bottom, bg);
}

void draw_caption(const SheetRect& r, const char* name, const SheetImage& image) {
  ImGui::SetCursorScreenPos(ImVec2(r.min.x, r.min.y + 2));
  ImGui::TextUnformatted(name);
  char size[48];
  if (image.bgr.empty())
    std::snprintf(size, sizeof size, "%s", image.problem.rfind("unreadable", 0) == 0 ? "unreadable" : "missing");
  else
    std::snprintf(size, sizeof size, "%d x %d", image.bgr.cols, image.bgr.rows);
  ImGui::SameLine();
  text_coloured(kMuted, size);
}

void draw_title(const SheetData& d, const SheetTextures& t, const SheetRect& r) {
  ImGui::SetCursorScreenPos(ImVec2(r.min.x + kMargin, r.min.y + 5));
  push_font(t.bold);
  ImGui::TextUnformatted(d.item_id.empty() ? "(no item)" : d.item_id.c_str());
  ImGui::PopFont();
  if (!d.layer.empty()) {
    ImGui::SameLine(0, 24);
    text_coloured(kMuted, "layer");
    ImGui::SameLine();
    ImGui::TextUnformatted(d.layer.c_str());
  }
  if (!d.status.empty()) {
    ImGui::SameLine(0, 24);
    text_coloured(kMuted, "status");
    ImGui::SameLine();
    text_coloured(status_colour(d.status), d.status);
  }
  // Colour legend, right-aligned, so a sheet read on its own explains its boxes.
  ImDrawList& dl = *ImGui::GetWindowDrawList();
  const float swatch = 12, gap = 6, spacing = 16;
  float x = r.max.x - kMargin;
  const float text_y = r.min.y + 5;
  for (BoxSource s : {BoxSource::InfraOnly, BoxSource::EgoOnly, BoxSource::Both}) {
    const char* name = s == BoxSource::Both      ? "both"
                       : s == BoxSource::EgoOnly ? "ego only"
                                                 : "roadside only";
    const float w = ImGui::CalcTextSize(name).x;
    x -= w;
    dl.AddText(ImVec2(x, text_y), ImGui::GetColorU32(ImGuiCol_Text), name);
    x -= gap + swatch;
    const float sy = std::floor(r.min.y + (r.height() - swatch) / 2);
    dl.AddRectFilled(ImVec2(x, sy), ImVec2(x + swatch, sy + swatch), box_source_colour(s));
    x -= spacing;
  }
  dl.AddLine(ImVec2(r.min.x, r.max.y - 0.5f), ImVec2(r.max.x, r.max.y - 0.5f), kRule);
}

ImGuiWindowFlags panel_flags(const SheetDrawOptions& o) {
  // Offscreen, a scrollbar would only narrow the text; the sheet grows instead.
  return o.scroll_panels ? ImGuiWindowFlags_None : ImGuiWindowFlags_NoScrollbar | ImGuiWindowFlags_NoScrollWithMouse;
}

// The height of what the current child window holds (its cursor sits below the last item).
float content_height() { return ImGui::GetCursorPosY(); }  // scroll included

void draw_text_panel(const SheetData& d, const SheetTextures& t, const SheetRect& r, const SheetDrawOptions& o,
                     float& measured) {
  ImGui::SetCursorScreenPos(r.min);
  ImGui::BeginChild("##sheet_text", ImVec2(r.width(), r.height()), false, panel_flags(o));
  bool first = true;
  for (const SheetTextBlock& block : d.text) {
    if (!first) ImGui::Spacing();
    first = false;
    if (!block.heading.empty()) heading(t, block.heading);
    if (!block.body.empty()) text_wrapped(block.body);
  }
  if (!d.history.empty()) {
    if (!first) ImGui::Spacing();
    heading(t, "History");
    for (const SheetHistoryEntry& h : d.history) {
      if (!h.retracted) {
        text_wrapped(h.text);
        continue;
      }
      ImGui::PushStyleColor(ImGuiCol_Text, to_vec4(kMuted));
      text_wrapped(h.text);
      ImGui::PopStyleColor();
      // Struck through: still on record, no longer counted.
      const ImVec2 lo = ImGui::GetItemRectMin(), hi = ImGui::GetItemRectMax();
      const float y = std::floor(lo.y + ImGui::GetTextLineHeight() / 2) + 0.5f;
      ImGui::GetWindowDrawList()->AddLine(ImVec2(lo.x, y), ImVec2(std::min(hi.x, lo.x + ImGui::CalcTextSize(sheet_text(h.text).c_str()).x), y), kMuted);
    }
  }
  measured = content_height();
  ImGui::EndChild();
}

void draw_fields(const SheetData& d, const SheetTextures& t) {
  heading(t, "Rule-computed fields");
  if (!ImGui::BeginTable("##fields", 2, ImGuiTableFlags_BordersInnerH | ImGuiTableFlags_RowBg))
    return;
  // Explicit weights: stretch columns sized from their content would need a frame to measure.
  ImGui::TableSetupColumn("key", ImGuiTableColumnFlags_WidthStretch, 1.0f);
  ImGui::TableSetupColumn("value", ImGuiTableColumnFlags_WidthStretch, 2.0f);
  for (const SheetField& f : d.fields) {
    ImGui::TableNextRow();
    ImGui::TableNextColumn();
    ImGui::PushStyleColor(ImGuiCol_Text, to_vec4(kMuted));
    text_wrapped(f.key);
    ImGui::PopStyleColor();
    ImGui::TableNextColumn();
    text_wrapped(f.value);
  }
  ImGui::EndTable();
}

void draw_checks(const SheetData& d, const SheetTextures& t) {
  size_t failed = 0;
  for (const SheetCheck& c : d.checks) failed += c.passed ? 0 : 1;
  char title[64];
  std::snprintf(title, sizeof title, "Checks (%zu of %zu failed)", failed, d.checks.size());
  heading(t, title);
  for (const SheetCheck& c : d.checks) {
    push_font(t.bold);
    text_coloured(c.passed ? kPassGreen : kFailRed, c.passed ? "PASS" : "FAIL");
    ImGui::PopFont();
    ImGui::SameLine();
    std::string line = c.name;
    if (!c.message.empty()) line += ": " + c.message;
    if (!c.passed) ImGui::PushStyleColor(ImGuiCol_Text, to_vec4(kFailRed));
    text_wrapped(line);
    if (!c.passed) ImGui::PopStyleColor();
  }
}

constexpr ImU32 kQueriedRow = rgb(255, 240, 170);

std::string distance_text(double m) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.1f", m);
  return buf;
}

// Every row, the queried objects first on a highlighted band. Columns are as wide as their
// widest cell, so no value is cut or wrapped (the minimum sheet width leaves room for them).
void draw_objects(const SheetData& d, const SheetTextures& t) {
  size_t queried = 0;
  for (const SheetObjectRow& o : d.objects) queried += o.queried;
  char title[96];
  if (queried)
    std::snprintf(title, sizeof title, "Object catalog (%zu objects; the %zu queried first, highlighted)",
                  d.objects.size(), queried);
  else
    std::snprintf(title, sizeof title, "Object catalog (%zu objects)", d.objects.size());
  heading(t, title);
  std::vector<const SheetObjectRow*> rows;
  for (const SheetObjectRow& o : d.objects)
    if (o.queried) rows.push_back(&o);
  for (const SheetObjectRow& o : d.objects)
    if (!o.queried) rows.push_back(&o);

  constexpr int kColumns = 7;
  const char* names[kColumns] = {"id", "in views", "category", "dist m", "position", "source", "motion"};
  float widths[kColumns];
  for (int c = 0; c < kColumns; ++c) widths[c] = ImGui::CalcTextSize(names[c]).x;
  ImFont* bold = t.bold ? t.bold : ImGui::GetFont();
  for (const SheetObjectRow* o : rows) {
    const float id_w = o->queried ? bold->CalcTextSizeA(bold->FontSize, FLT_MAX, 0, o->id.c_str()).x
                                  : ImGui::CalcTextSize(o->id.c_str()).x;
    const std::string cells[kColumns] = {"",          o->view_token, o->category, distance_text(o->distance_m),
                                         o->position, box_source_name(o->source), o->motion};
    widths[0] = std::max(widths[0], id_w);
    for (int c = 1; c < kColumns; ++c) widths[c] = std::max(widths[c], ImGui::CalcTextSize(cells[c].c_str()).x);
  }
  constexpr ImGuiTableFlags flags = ImGuiTableFlags_BordersInnerH | ImGuiTableFlags_RowBg |
                                    ImGuiTableFlags_NoSavedSettings | ImGuiTableFlags_SizingFixedFit;
  if (!ImGui::BeginTable("##objects", kColumns, flags)) return;
  for (int c = 0; c < kColumns; ++c)
    ImGui::TableSetupColumn(names[c], ImGuiTableColumnFlags_WidthFixed, std::ceil(widths[c]) + 4);
  ImGui::TableHeadersRow();
  for (const SheetObjectRow* o : rows) {
    ImGui::TableNextRow();
    if (o->queried) ImGui::TableSetBgColor(ImGuiTableBgTarget_RowBg1, kQueriedRow);
    ImGui::TableNextColumn();
    if (o->queried) push_font(t.bold);
    ImGui::TextUnformatted(o->id.c_str());
    if (o->queried) ImGui::PopFont();
    ImGui::TableNextColumn();
    ImGui::TextUnformatted(o->view_token.c_str());
    ImGui::TableNextColumn();
    ImGui::TextUnformatted(o->category.c_str());
    ImGui::TableNextColumn();
    ImGui::TextUnformatted(distance_text(o->distance_m).c_str());
    ImGui::TableNextColumn();
    ImGui::TextUnformatted(o->position.c_str());
    ImGui::TableNextColumn();
    text_coloured(box_source_colour(o->source), box_source_name(o->source));
    ImGui::TableNextColumn();
    ImGui::TextUnformatted(o->motion.c_str());
  }
  ImGui::EndTable();
}

void draw_details_panel(const SheetData& d, const SheetTextures& t, const SheetRect& r, const SheetDrawOptions& o,
                        float& measured) {
  ImGui::SetCursorScreenPos(r.min);
  ImGui::BeginChild("##sheet_details", ImVec2(r.width(), r.height()), false, panel_flags(o));
  // Sections appear only when they have content, so an empty sheet has an empty panel.
  bool first = true;
  auto section = [&](bool present, void (*draw)(const SheetData&, const SheetTextures&)) {
    if (!present) return;
    if (!first) ImGui::Spacing();
    first = false;
    draw(d, t);
  };
  section(!d.fields.empty(), draw_fields);
  section(!d.checks.empty(), draw_checks);
  section(!d.objects.empty(), draw_objects);
  measured = content_height();
  ImGui::EndChild();
}

}  // namespace

std::string sheet_text(const std::string& s, size_t max_chars) {
  size_t chars = 0, cut = s.size();
  for (size_t i = 0; i < s.size(); ++i) {
    if ((static_cast<unsigned char>(s[i]) & 0xC0) == 0x80) continue;
    if (chars == max_chars) cut = i;
    ++chars;
  }
  if (chars <= max_chars) return s;
  std::string n = std::to_string(chars - max_chars);
  for (int at = static_cast<int>(n.size()) - 3; at > 0; at -= 3) n.insert(static_cast<size_t>(at), ",");
  return s.substr(0, cut) + " \u2026 [" + n + " more characters not shown]";
}

const char* box_source_name(BoxSource s) {
  switch (s) {
    case BoxSource::Both: return "both";
    case BoxSource::EgoOnly: return "ego_only";
    case BoxSource::InfraOnly: return "infra_only";
  }
  return "both";
}

ImU32 box_source_colour(BoxSource s) {
  switch (s) {
    case BoxSource::Both: return kBothGreen;
    case BoxSource::EgoOnly: return kEgoBlue;
    case BoxSource::InfraOnly: return kInfraOrange;
  }
  return kBothGreen;
}

SheetLayout sheet_layout(ImVec2 size, float page_height) {
  const float w = std::floor(size.x), h = std::floor(size.y);
  const float page_h = page_height > 0 ? std::floor(page_height) : h;
  SheetLayout L;
  L.title = {{0, 0}, {w, kTitleH}};
  L.footer = {{0, h - kFooterH}, {w, h}};
  const float panel_w = std::floor((w - 3 * kMargin) / 2);
  const float caption_y = kTitleH + 2;
  const float image_y = caption_y + kCaptionH;
  // 16:9 panels (both SPD cameras are 1920x1080), but never more than 55 % of the height so
  // the annotation keeps room on short sheets.
  const float panel_h = std::floor(std::min(panel_w * 9 / 16, page_h * 0.55f));
  const float left = kMargin, right = w - kMargin - panel_w;
  L.ego_caption = {{left, caption_y}, {left + panel_w, image_y}};
  L.roadside_caption = {{right, caption_y}, {right + panel_w, image_y}};
  L.ego_area = {{left, image_y}, {left + panel_w, image_y + panel_h}};
  L.roadside_area = {{right, image_y}, {right + panel_w, image_y + panel_h}};
  const float text_y = image_y + panel_h + kMargin;
  const float text_bottom = std::max(text_y, L.footer.min.y - kMargin);
  L.text_panel = {{left, text_y}, {left + panel_w, text_bottom}};
  L.details_panel = {{right, text_y}, {right + panel_w, text_bottom}};
  return L;
}

std::string sheet_size_problem(int width, int height) {
  if (width >= kMinSheetWidth && height >= kMinSheetHeight) return "";
  return "a sheet of " + std::to_string(width) + "x" + std::to_string(height) +
         " pixels is too small to read: every catalog column and text line needs at least " +
         std::to_string(kMinSheetWidth) + "x" + std::to_string(kMinSheetHeight);
}

float sheet_height_for(ImVec2 page, const SheetContentHeights& content) {
  const SheetLayout L = sheet_layout(page);
  const float overflow = std::max(content.text, content.details) - L.text_panel.height();
  return std::floor(page.y) + std::max(0.0f, std::ceil(overflow));
}

SheetRect letterbox(const SheetRect& area, int image_width, int image_height) {
  if (image_width <= 0 || image_height <= 0) return area;
  const float scale = std::min(area.width() / static_cast<float>(image_width),
                               area.height() / static_cast<float>(image_height));
  const float w = std::round(static_cast<float>(image_width) * scale);
  const float h = std::round(static_cast<float>(image_height) * scale);
  const float x = std::floor(area.min.x + (area.width() - w) / 2);
  const float y = std::floor(area.min.y + (area.height() - h) / 2);
  return {{x, y}, {x + w, y + h}};
}

void apply_sheet_style(ImGuiStyle& style) {
  ImGui::StyleColorsLight(&style);
  style.WindowRounding = style.ChildRounding = style.FrameRounding = 0;
  style.ScrollbarRounding = style.GrabRounding = style.TabRounding = 0;
  style.WindowBorderSize = style.ChildBorderSize = 0;
  style.ItemSpacing = ImVec2(8, 3);
  style.CellPadding = ImVec2(4, 2);
  style.Colors[ImGuiCol_WindowBg] = to_vec4(rgb(250, 250, 250));
  style.Colors[ImGuiCol_ChildBg] = ImVec4(0, 0, 0, 0);
  style.Colors[ImGuiCol_Text] = to_vec4(rgb(25, 28, 34));
  style.Colors[ImGuiCol_TableRowBgAlt] = to_vec4(rgb(238, 239, 241));  // paper: tableBandGray
  style.Colors[ImGuiCol_TableHeaderBg] = to_vec4(rgb(226, 238, 249));  // paper: tableBandBlue
}

ImFont* add_sheet_fonts(ImFontAtlas& atlas) {
  // Latin-1 plus general punctuation (dashes, quotes), arrows and the degree sign's block, which
  // drafted text uses; everything else shows as '?'.
  static const ImWchar ranges[] = {0x0020, 0x00FF, 0x2000, 0x206F, 0x2190, 0x21FF, 0};
  const char* regular = "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf";
  const char* bold = "/usr/share/fonts/truetype/dejavu/DejaVuSans-Bold.ttf";
  std::error_code ec;
  // ImGui asserts on a missing font file, so look first.
  if (!std::filesystem::exists(regular, ec)) {
    atlas.AddFontDefault();
    return nullptr;
  }
  atlas.AddFontFromFileTTF(regular, 16.0f, nullptr, ranges);
  if (!std::filesystem::exists(bold, ec)) return nullptr;
  return atlas.AddFontFromFileTTF(bold, 16.0f, nullptr, ranges);
}

void draw_sheet(const SheetData& data, const SheetTextures& textures, ImVec2 size, const SheetDrawOptions& options,
                SheetContentHeights* measured) {
  const SheetLayout L = sheet_layout(size, options.page_height);
  ImGui::SetNextWindowPos(ImVec2(0, 0));
  ImGui::SetNextWindowSize(size);
  constexpr ImGuiWindowFlags flags =
      ImGuiWindowFlags_NoDecoration | ImGuiWindowFlags_NoMove | ImGuiWindowFlags_NoSavedSettings |
      ImGuiWindowFlags_NoBringToFrontOnFocus | ImGuiWindowFlags_NoNav |
      ImGuiWindowFlags_NoScrollWithMouse | ImGuiWindowFlags_NoBackground;
  ImGui::PushStyleVar(ImGuiStyleVar_WindowPadding, ImVec2(0, 0));
  ImGui::Begin("##covlm_sheet", nullptr, flags);
  ImGui::PopStyleVar();
  ImDrawList& dl = *ImGui::GetWindowDrawList();
  fill_background(dl, L, ImVec2(std::floor(size.x), std::floor(size.y)));

  draw_title(data, textures, L.title);
  draw_caption(L.ego_caption, "Ego view (vehicle camera)", data.ego);
  draw_caption(L.roadside_caption, "Roadside view (infrastructure camera)", data.roadside);
  draw_image_panel(dl, L.ego_area, textures.ego, data.ego, "EGO", textures);
  draw_image_panel(dl, L.roadside_area, textures.roadside, data.roadside, "ROADSIDE", textures);
  SheetContentHeights heights;
  draw_text_panel(data, textures, L.text_panel, options, heights.text);
  draw_details_panel(data, textures, L.details_panel, options, heights.details);
  if (measured) *measured = heights;

  dl.AddLine(ImVec2(L.footer.min.x, L.footer.min.y + 0.5f),
             ImVec2(L.footer.max.x, L.footer.min.y + 0.5f), kRule);
  ImGui::SetCursorScreenPos(ImVec2(L.footer.min.x + kMargin, L.footer.min.y + 4));
  text_coloured(kMuted, data.footer);
  ImGui::End();
}

}  // namespace covlm::review
