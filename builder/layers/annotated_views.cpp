#include "builder/layers/annotated_views.h"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <stdexcept>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "builder/geometry/label_placement.h"
#include "builder/layers/cdqa.h"
#include "builder/spd/transforms.h"
#include "builder/util/sha256.h"

namespace covlm::views {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

constexpr int kFont = cv::FONT_HERSHEY_SIMPLEX;
constexpr int kTextThickness = 2;
constexpr int kLabelPad = 3;

[[noreturn]] void fail(const fs::path& file, const std::string& field, const std::string& what) {
  throw std::runtime_error(file.string() + (field.empty() ? "" : ": field '" + field + "'") + ": " + what);
}

json read_json(const fs::path& file) {
  const std::string bytes = read_file_bytes(file);  // names the file when it cannot be read
  try {
    return json::parse(bytes);
  } catch (const json::parse_error& e) {
    fail(file, "", std::string("malformed JSON: ") + e.what());
  }
}

// Numbers of a possibly nested array, flattened row by row ([[a], [b]] and [a, b] alike).
void flatten(const json& j, std::vector<double>& out) {
  if (j.is_number()) out.push_back(j.get<double>());
  else if (j.is_array())
    for (const auto& e : j) flatten(e, out);
  else
    throw std::runtime_error("not a number");
}

std::vector<double> numbers(const fs::path& file, const json& obj, const char* key, size_t n) {
  auto it = obj.find(key);
  if (it == obj.end()) fail(file, key, "missing");
  std::vector<double> v;
  try {
    flatten(*it, v);
  } catch (const std::exception&) {
    fail(file, key, "expected " + std::to_string(n) + " numbers");
  }
  if (v.size() != n) fail(file, key, "expected " + std::to_string(n) + " numbers, found " + std::to_string(v.size()));
  return v;
}

spd::Intrinsics read_intrinsics(const fs::path& file) {
  const json j = read_json(file);
  if (!j.is_object()) fail(file, "", "expected an object");
  spd::Intrinsics k;
  if (j.contains("P")) {  // a 3x4 projection whose left 3x3 is K, tried first as UniV2X does
    const auto P = numbers(file, j, "P", 12);
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) k.K(r, c) = P[static_cast<size_t>(4 * r + c)];
    k.from_P = true;
  } else {
    const auto K = numbers(file, j, "cam_K", 9);
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) k.K(r, c) = K[static_cast<size_t>(3 * r + c)];
  }
  return k;
}

geom::Rigid3 read_rigid(const fs::path& file) {
  json j = read_json(file);
  if (j.is_object() && j.contains("transform")) j = j["transform"];
  if (!j.is_object()) fail(file, "", "expected an object with rotation and translation");
  const auto R = numbers(file, j, "rotation", 9);
  const auto t = numbers(file, j, "translation", 3);
  geom::Rigid3 T;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) T.R(r, c) = R[static_cast<size_t>(3 * r + c)];
  T.t = {t[0], t[1], t[2]};
  return T;
}

std::optional<double> number_of(const json& j, const char* key) {
  auto it = j.find(key);
  if (it == j.end()) return std::nullopt;
  if (it->is_number()) return it->get<double>();
  if (it->is_string()) {  // some SPD exports quote numbers
    try {
      return std::stod(it->get<std::string>());
    } catch (const std::exception&) {
    }
  }
  return std::nullopt;
}

std::string string_of(const json& j, const char* key) {
  auto it = j.find(key);
  if (it == j.end()) return {};
  if (it->is_string()) return it->get<std::string>();
  if (it->is_number_integer()) return std::to_string(it->get<long long>());
  return {};
}

// Labels of a label file; a label without a token is skipped (nothing can refer to it).
std::vector<spd::Label> read_labels(const fs::path& file) {
  const json j = read_json(file);
  if (!j.is_array()) fail(file, "", "expected an array of labels");
  std::vector<spd::Label> out;
  for (size_t i = 0; i < j.size(); ++i) {
    const json& l = j[i];
    if (!l.is_object()) fail(file, "[" + std::to_string(i) + "]", "expected an object");
    spd::Label x;
    x.token = string_of(l, "token");
    if (x.token.empty()) continue;
    x.track_id = string_of(l, "track_id");
    if (auto b = l.find("2d_box"); b != l.end() && b->is_object()) {
      x.box2d.xmin = number_of(*b, "xmin").value_or(0);
      x.box2d.ymin = number_of(*b, "ymin").value_or(0);
      x.box2d.xmax = number_of(*b, "xmax").value_or(0);
      x.box2d.ymax = number_of(*b, "ymax").value_or(0);
    }
    if (auto d = l.find("3d_dimensions"); d != l.end() && d->is_object()) {
      x.h = number_of(*d, "h").value_or(0);
      x.w = number_of(*d, "w").value_or(0);
      x.l = number_of(*d, "l").value_or(0);
    }
    if (auto c = l.find("3d_location"); c != l.end() && c->is_object())
      x.center = {number_of(*c, "x").value_or(0), number_of(*c, "y").value_or(0), number_of(*c, "z").value_or(0)};
    x.yaw = number_of(l, "rotation").value_or(0);
    out.push_back(std::move(x));
  }
  return out;
}

bool positive_area(const spd::Box2D& b) { return b.xmax > b.xmin && b.ymax > b.ymin; }

// The box clipped to the image; nullopt when nothing of it is inside.
std::optional<cv::Rect2d> clip(const spd::Box2D& b, cv::Size size) {
  const double x0 = std::max(0.0, b.xmin), y0 = std::max(0.0, b.ymin);
  const double x1 = std::min(static_cast<double>(size.width), b.xmax);
  const double y1 = std::min(static_cast<double>(size.height), b.ymax);
  if (x1 <= x0 || y1 <= y0) return std::nullopt;
  return cv::Rect2d(x0, y0, x1 - x0, y1 - y0);
}

// The smallest scale (in steps of 1/64) whose digits and capitals are at least min_height tall.
double text_scale(int min_height) {
  int base = 0;
  double scale = 0.25;
  while (cv::getTextSize("O0", kFont, scale, kTextThickness, &base).height < min_height) scale += 1.0 / 64;
  return scale;
}

}  // namespace

cv::Size budget_size(cv::Size source, const ViewRules& rules) {
  // Qwen2-VL's smart_resize, the resize the paper's budget refers to: sides rounded to the
  // multiple; over budget, both sides scaled by the same factor and floored to the multiple.
  const double m = rules.side_multiple;
  const double w = std::max(1, source.width), h = std::max(1, source.height);
  double wb = std::max(m, std::round(w / m) * m), hb = std::max(m, std::round(h / m) * m);
  if (wb * hb > static_cast<double>(rules.pixel_budget)) {
    const double beta = std::sqrt(w * h / static_cast<double>(rules.pixel_budget));
    wb = std::max(m, std::floor(w / beta / m + 1e-9) * m);
    hb = std::max(m, std::floor(h / beta / m + 1e-9) * m);
  }
  return {static_cast<int>(wb), static_cast<int>(hb)};
}

cv::Mat draw_annotated_view(const cv::Mat& source, const std::vector<ViewBox>& boxes, const ViewRules& rules,
                            std::vector<DrawnBox>* drawn) {
  const cv::Size size = budget_size(source.size(), rules);
  cv::Mat out;
  cv::resize(source, out, size, 0, 0, cv::INTER_AREA);
  const double sx = static_cast<double>(size.width) / source.cols;
  const double sy = static_cast<double>(size.height) / source.rows;
  const cv::Scalar colour(rules.colour_bgr[0], rules.colour_bgr[1], rules.colour_bgr[2]);
  static thread_local std::pair<int, double> cached{-1, 0.0};
  if (cached.first != rules.min_text_height_px) cached = {rules.min_text_height_px, text_scale(rules.min_text_height_px)};
  const double scale = cached.second;
  const cv::Rect image(0, 0, size.width, size.height);
  // Every box first, then every label, so that no box line crosses a label.
  struct Item {
    const ViewBox* b;
    cv::Rect r;
    std::string text;
    cv::Size ts;
    int base;
  };
  std::vector<Item> items;
  std::vector<placement::LabelRequest> requests;
  for (const ViewBox& b : boxes) {
    const int x0 = static_cast<int>(std::lround(b.box.x * sx)), y0 = static_cast<int>(std::lround(b.box.y * sy));
    const int x1 = static_cast<int>(std::lround((b.box.x + b.box.width) * sx));
    const int y1 = static_cast<int>(std::lround((b.box.y + b.box.height) * sy));
    const cv::Rect r = cv::Rect(cv::Point(x0, y0), cv::Point(std::max(x1, x0 + 1), std::max(y1, y0 + 1))) & image;
    if (r.empty()) continue;
    cv::rectangle(out, r, colour, rules.line_px, cv::LINE_8);
    Item it{&b, r, b.text.empty() ? b.token : b.text, {}, 0};
    it.ts = cv::getTextSize(it.text, kFont, scale, kTextThickness, &it.base);
    requests.push_back({{static_cast<float>(r.x), static_cast<float>(r.y), static_cast<float>(r.x + r.width),
                         static_cast<float>(r.y + r.height)},
                        static_cast<float>(it.ts.width + 2 * kLabelPad),
                        static_cast<float>(it.ts.height + it.base + 2 * kLabelPad)});
    items.push_back(std::move(it));
  }
  const auto placed = placement::place_labels(
      requests, {0, 0, static_cast<float>(size.width), static_cast<float>(size.height)});
  // Leader lines before any label, so that no line crosses a label's text.
  for (size_t i = 0; i < items.size(); ++i) {
    if (!placed[i] || !placed[i]->leader) continue;
    const placement::Rect& p = placed[i]->label;
    const cv::Rect& r = items[i].r;
    // From the label's edge nearest the box to the box's top-left corner.
    const cv::Point from(static_cast<int>(p.x0) + 1, static_cast<int>(p.y1) <= r.y ? static_cast<int>(p.y1) - 1
                                                                                   : static_cast<int>(p.y0));
    cv::line(out, from, r.tl(), colour, 1, cv::LINE_8);
  }
  for (size_t i = 0; i < items.size(); ++i) {
    const Item& it = items[i];
    DrawnBox d{it.b->token, it.text, it.r, {}, false};
    if (placed[i]) {
      const placement::Rect& p = placed[i]->label;
      const cv::Rect label(static_cast<int>(p.x0), static_cast<int>(p.y0), static_cast<int>(p.width()),
                           static_cast<int>(p.height()));
      d.label = label;
      d.leader = placed[i]->leader;
      cv::rectangle(out, label, colour, cv::FILLED, cv::LINE_8);
      cv::putText(out, it.text, {label.x + kLabelPad, label.y + kLabelPad + it.ts.height}, kFont, scale,
                  cv::Scalar(0, 0, 0), kTextThickness, cv::LINE_AA);
    }
    if (drawn) drawn->push_back(std::move(d));
  }
  return out;
}

json drawn_json(cv::Size size, const std::vector<DrawnBox>& drawn) {
  auto rect = [](const cv::Rect& r) { return json::array({r.x, r.y, r.width, r.height}); };
  json labels = json::array();
  for (const DrawnBox& d : drawn)
    labels.push_back({{"token", d.token},
                      {"text", d.text},
                      {"box", rect(d.box)},
                      {"label", d.label.empty() ? json() : rect(d.label)},
                      {"leader", d.leader}});
  return {{"size", {size.width, size.height}}, {"labels", std::move(labels)}};
}

std::string encode_jpeg(const cv::Mat& image, int quality) {
  std::vector<uchar> buf;
  const std::vector<int> params = {cv::IMWRITE_JPEG_QUALITY, quality, cv::IMWRITE_JPEG_OPTIMIZE, 0,
                                   cv::IMWRITE_JPEG_PROGRESSIVE, 0};
  if (!cv::imencode(".jpg", image, buf, params)) throw std::runtime_error("JPEG encoding failed");
  return std::string(buf.begin(), buf.end());
}

std::string blank_jpeg(cv::Size size, int quality) {
  return encode_jpeg(cv::Mat(size, CV_8UC3, cv::Scalar(0, 0, 0)), quality);
}

cv::Mat decode_jpeg_file(const fs::path& file) {
  std::error_code ec;
  if (!fs::is_regular_file(file, ec)) throw std::runtime_error(file.string() + ": source image not found");
  const std::string bytes = read_file_bytes(file);
  // A whole JPEG starts with SOI (FF D8) and ends with EOI (FF D9); libjpeg fills a truncated
  // file's missing rows with grey and only warns, so the check comes first.
  const auto u = [&](size_t i) { return static_cast<unsigned char>(bytes[i]); };
  if (bytes.size() < 4 || u(0) != 0xFF || u(1) != 0xD8)
    throw std::runtime_error(file.string() + ": not a JPEG (no start-of-image marker)");
  size_t end = bytes.size();
  while (end > 2 && (u(end - 1) == 0x00 || u(end - 1) == '\n' || u(end - 1) == '\r')) --end;  // trailing padding
  if (u(end - 2) != 0xFF || u(end - 1) != 0xD9)
    throw std::runtime_error(file.string() + ": truncated JPEG (no end-of-image marker)");
  const cv::Mat raw(1, static_cast<int>(bytes.size()), CV_8UC1, const_cast<char*>(bytes.data()));
  cv::Mat img = cv::imdecode(raw, cv::IMREAD_COLOR);
  if (img.empty()) throw std::runtime_error(file.string() + ": cannot decode the JPEG");
  return img;
}

SideFiles read_side_files(const fs::path& spd_root, bool vehicle_side, const std::string& frame_id) {
  const fs::path side = spd_root / (vehicle_side ? "vehicle-side" : "infrastructure-side");
  const std::string name = frame_id + ".json";
  SideFiles f;
  f.intrinsics = read_intrinsics(side / "calib" / "camera_intrinsic" / name);
  f.lidar_to_camera = read_rigid(side / "calib" / (vehicle_side ? "lidar_to_camera" : "virtuallidar_to_camera") / name);
  for (auto& l : read_labels(side / "label" / (vehicle_side ? "lidar" : "virtuallidar") / name)) {
    std::string token = l.token;
    f.lidar_labels.emplace(std::move(token), std::move(l));
  }
  f.camera_labels = read_labels(side / "label" / "camera" / name);
  return f;
}

std::optional<cv::Rect2d> label_box(const SideFiles& side, const std::string& label_token, cv::Size image_size) {
  const auto it = side.lidar_labels.find(label_token);
  if (it == side.lidar_labels.end()) return std::nullopt;
  const spd::Label& l = it->second;
  // The camera label of the same object: the same token, else the same track id.
  const spd::Label* cam = nullptr;
  for (const auto& c : side.camera_labels)
    if (c.token == l.token) cam = &c;
  if (!cam && !l.track_id.empty() && l.track_id != "-1")
    for (const auto& c : side.camera_labels)
      if (c.track_id == l.track_id) {
        cam = &c;
        break;
      }
  if (cam && positive_area(cam->box2d)) return clip(cam->box2d, image_size);
  if (l.l <= 0 || l.w <= 0 || l.h <= 0) return std::nullopt;
  const auto projected = spd::project_box(side.intrinsics, side.lidar_to_camera, l);  // nullopt behind
  if (!projected) return std::nullopt;
  return clip(*projected, image_size);
}

std::vector<ViewBox> view_boxes(const std::vector<ViewObject>& objects, const SideFiles& side, bool ego_view,
                                cv::Size image_size, const ViewRules& rules) {
  std::vector<ViewBox> out;
  for (const auto& o : objects) {
    const bool seen = o.source == SourceView::Both || o.source == (ego_view ? SourceView::EgoOnly : SourceView::InfraOnly);
    if (!seen) continue;
    const std::string& label = ego_view ? o.ego_label_token : o.infra_label_token;
    if (label.empty()) continue;
    if (auto b = label_box(side, label, image_size))
      out.push_back({o.token, *b, rules.label_distance ? o.token + " " + format_distance(o.distance_m) : o.token});
  }
  return out;
}

}  // namespace covlm::views
