#include "builder/spd/lane_map.h"

#include <simdjson.h>

#include <algorithm>
#include <charconv>
#include <chrono>
#include <cmath>

#include "builder/spd/json_access.h"
#include "builder/util/sha256.h"

namespace covlm::spd {
namespace {

namespace dom = simdjson::dom;
using Vec2 = Eigen::Vector2d;

// A broken 35 MB map could name every one of its points; the first few say what is wrong.
constexpr size_t kMaxProblems = 20;

std::string_view trim(std::string_view s) {
  while (!s.empty() && (s.front() == ' ' || s.front() == '\t')) s.remove_prefix(1);
  while (!s.empty() && (s.back() == ' ' || s.back() == '\t')) s.remove_suffix(1);
  return s;
}

bool parse_number(std::string_view s, double& out) {
  s = trim(s);
  if (!s.empty() && s.front() == '+') s.remove_prefix(1);
  const auto [end, ec] = std::from_chars(s.data(), s.data() + s.size(), out);
  return ec == std::errc() && end == s.data() + s.size() && std::isfinite(out);
}

// One boundary: a list of at least two "(x, y)" strings with finite coordinates.
bool read_boundary(json::FileChecker& fc, dom::object lane, const json::Path& at, std::string_view key,
                   std::vector<Vec2>& out) {
  dom::element e;
  dom::array arr;
  const json::Path here = at.key(key);
  if (!fc.member(lane, at, key, e) || !fc.as_array(e, here, arr)) return false;
  size_t i = 0;
  for (dom::element pt : arr) {
    std::string_view s;
    Vec2 p;
    if (pt.get_string().get(s) != simdjson::SUCCESS || !parse_map_point(s, p)) {
      fc.problem(here.index(i), "expected a point string \"(x, y)\" with finite numbers, found " + json::describe(pt));
      return false;
    }
    out.push_back(p);
    ++i;
  }
  if (out.size() < 2) {
    fc.problem(here, "expected at least two points, found " + std::to_string(out.size()));
    return false;
  }
  return true;
}

}  // namespace

bool parse_map_point(std::string_view s, Vec2& out) {
  s = trim(s);
  if (s.size() < 2 || s.front() != '(' || s.back() != ')') return false;
  s = s.substr(1, s.size() - 2);
  const size_t comma = s.find(',');
  if (comma == std::string_view::npos || s.find(',', comma + 1) != std::string_view::npos) return false;
  double x = 0, y = 0;
  if (!parse_number(s.substr(0, comma), x) || !parse_number(s.substr(comma + 1), y)) return false;
  out = Vec2(x, y);
  return true;
}

bool polygon_contains(const std::vector<Vec2>& ring, const Vec2& p) {
  bool in = false;
  for (size_t i = 0, j = ring.size() - 1; i < ring.size(); j = i++) {
    const Vec2& a = ring[i];
    const Vec2& b = ring[j];
    if ((a.y() > p.y()) != (b.y() > p.y()) &&
        p.x() < (b.x() - a.x()) * (p.y() - a.y()) / (b.y() - a.y()) + a.x())
      in = !in;
  }
  return in;
}

LaneMap read_lane_map(const std::filesystem::path& path, const std::string& display_name,
                      const Eigen::AlignedBox2d& keep_area) {
  const auto t0 = std::chrono::steady_clock::now();
  LaneMap m;
  m.file = display_name;
  std::vector<Problem> all;
  json::FileChecker fc(display_name, all);
  const auto finish = [&] {
    for (size_t i = 0; i < std::min(all.size(), kMaxProblems); ++i) m.problems.push_back(all[i]);
    if (all.size() > kMaxProblems)
      m.problems.push_back({display_name, "", "and " + std::to_string(all.size() - kMaxProblems) + " more problems"});
    m.read_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    return m;
  };

  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) {
    fc.problem("", "missing (no map file for this intersection_loc)");
    return finish();
  }
  std::string bytes;
  try {
    bytes = read_file_bytes(path);
  } catch (const std::exception& e) {
    fc.problem("", std::string("unreadable: ") + e.what());
    return finish();
  }
  m.sha256 = sha256_hex(bytes);
  dom::parser parser;
  dom::element root;
  const simdjson::padded_string padded(bytes);
  if (const auto err = parser.parse(padded).get(root); err != simdjson::SUCCESS) {
    const auto where = json::locate_syntax_error(bytes);
    fc.problem(where.path, "malformed JSON: " + std::string(simdjson::error_message(err)) +
                               (where.message.empty() ? "" : " (" + where.message + ")"));
    return finish();
  }
  const json::Path top;
  dom::object obj, lanes;
  dom::element lanes_el;
  if (!fc.as_object(root, top, obj) || !fc.member(obj, top, "LANE", lanes_el) ||
      !fc.as_object(lanes_el, top.key("LANE"), lanes))
    return finish();

  const json::Path lane_root = top.key("LANE");
  for (auto [key, value] : lanes) {
    ++m.lanes_in_file;
    const json::Path at = lane_root.key(key);
    dom::object lane;
    if (!fc.as_object(value, at, lane)) continue;
    LanePolygon poly;
    poly.id = std::string(key);
    std::vector<Vec2> left, right;
    const bool ok_left = read_boundary(fc, lane, at, "left_boundary", left);
    const bool ok_right = read_boundary(fc, lane, at, "right_boundary", right);
    const bool ok_type = fc.get_string(lane, at, "lane_type", poly.lane_type);
    if (!ok_left || !ok_right || !ok_type) continue;
    poly.ring = std::move(left);
    poly.ring.insert(poly.ring.end(), right.rbegin(), right.rend());
    for (const Vec2& p : poly.ring) poly.box.extend(p);
    if (!keep_area.isEmpty() && poly.box.intersects(keep_area)) m.lanes.push_back(std::move(poly));
  }
  return finish();
}

LaneIndex::LaneIndex(std::vector<LanePolygon> lanes) : lanes_(std::move(lanes)) {
  for (const auto& l : lanes_) extent_.extend(l.box);
  if (lanes_.empty()) return;
  // About 10 m cells, but never more than ~65k of them whatever area the lanes cover.
  const Vec2 size = extent_.sizes();
  cell_ = std::max(10.0, std::sqrt(size.x() * size.y() / 65536.0));
  cols_ = std::max(1, static_cast<int>(std::ceil(size.x() / cell_)));
  rows_ = std::max(1, static_cast<int>(std::ceil(size.y() / cell_)));
  cells_.resize(static_cast<size_t>(cols_) * static_cast<size_t>(rows_));
  const auto col_of = [&](double x) { return std::clamp(static_cast<int>((x - extent_.min().x()) / cell_), 0, cols_ - 1); };
  const auto row_of = [&](double y) { return std::clamp(static_cast<int>((y - extent_.min().y()) / cell_), 0, rows_ - 1); };
  for (size_t i = 0; i < lanes_.size(); ++i) {
    const auto& b = lanes_[i].box;
    for (int r = row_of(b.min().y()); r <= row_of(b.max().y()); ++r)
      for (int c = col_of(b.min().x()); c <= col_of(b.max().x()); ++c)
        cells_[static_cast<size_t>(r) * static_cast<size_t>(cols_) + static_cast<size_t>(c)].push_back(
            static_cast<uint32_t>(i));
  }
}

std::vector<const LanePolygon*> LaneIndex::lanes_at(const Vec2& p) const {
  std::vector<const LanePolygon*> out;
  if (lanes_.empty() || !extent_.contains(p)) return out;
  const int c = std::min(static_cast<int>((p.x() - extent_.min().x()) / cell_), cols_ - 1);
  const int r = std::min(static_cast<int>((p.y() - extent_.min().y()) / cell_), rows_ - 1);
  for (uint32_t i : cells_[static_cast<size_t>(r) * static_cast<size_t>(cols_) + static_cast<size_t>(c)]) {
    const LanePolygon& l = lanes_[i];
    if (l.box.contains(p) && polygon_contains(l.ring, p)) out.push_back(&l);
  }
  return out;
}

}  // namespace covlm::spd
