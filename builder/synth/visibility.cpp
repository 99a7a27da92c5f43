#include "builder/synth/visibility.h"

#include <algorithm>
#include <cmath>
#include <numeric>

#include "builder/geometry/rigid.h"
#include "builder/spd/transforms.h"

namespace covlm::synth {
namespace {

struct Rect {
  double x0, y0, x1, y1;
  double area() const { return std::max(0.0, x1 - x0) * std::max(0.0, y1 - y0); }
};

// The unclipped pixel rectangle of a world box; nullopt if any corner is behind the camera.
std::optional<Rect> project_world_box(const WorldBox& b, const Camera& cam) {
  Rect r{1e18, 1e18, -1e18, -1e18};
  for (const auto& c : geom::box_corners(b.center, b.l, b.w, b.h, b.yaw)) {
    const auto px = geom::project_camera_point(cam.K, cam.world_to_camera * c);
    if (!px) return std::nullopt;
    r.x0 = std::min(r.x0, px->x());
    r.y0 = std::min(r.y0, px->y());
    r.x1 = std::max(r.x1, px->x());
    r.y1 = std::max(r.y1, px->y());
  }
  return r;
}

Rect clip(const Rect& r, int w, int h) {
  return {std::clamp(r.x0, 0.0, static_cast<double>(w)), std::clamp(r.y0, 0.0, static_cast<double>(h)),
          std::clamp(r.x1, 0.0, static_cast<double>(w)), std::clamp(r.y1, 0.0, static_cast<double>(h))};
}

// The convex hull of the projected corners (the box's silhouette), counter-clockwise in
// image coordinates (Andrew's monotone chain; deterministic, no library sort of ties needed).
std::vector<Eigen::Vector2d> silhouette(const WorldBox& b, const Camera& cam) {
  std::vector<Eigen::Vector2d> pts;
  for (const auto& c : geom::box_corners(b.center, b.l, b.w, b.h, b.yaw))
    pts.push_back(*geom::project_camera_point(cam.K, cam.world_to_camera * c));
  std::sort(pts.begin(), pts.end(), [](const Eigen::Vector2d& a, const Eigen::Vector2d& c) {
    return a.x() < c.x() || (a.x() == c.x() && a.y() < c.y());
  });
  const auto cross = [](const Eigen::Vector2d& o, const Eigen::Vector2d& a, const Eigen::Vector2d& c) {
    return (a.x() - o.x()) * (c.y() - o.y()) - (a.y() - o.y()) * (c.x() - o.x());
  };
  std::vector<Eigen::Vector2d> hull(2 * pts.size());
  size_t k = 0;
  for (size_t i = 0; i < pts.size(); ++i) {
    while (k >= 2 && cross(hull[k - 2], hull[k - 1], pts[i]) <= 0) --k;
    hull[k++] = pts[i];
  }
  for (size_t i = pts.size() - 1, t = k + 1; i > 0; --i) {
    while (k >= t && cross(hull[k - 2], hull[k - 1], pts[i - 1]) <= 0) --k;
    hull[k++] = pts[i - 1];
  }
  hull.resize(k > 0 ? k - 1 : 0);
  return hull;
}

bool inside_convex(const std::vector<Eigen::Vector2d>& hull, double x, double y) {
  if (hull.size() < 3) return false;
  for (size_t i = 0; i < hull.size(); ++i) {
    const Eigen::Vector2d& a = hull[i];
    const Eigen::Vector2d& b = hull[(i + 1) % hull.size()];
    if ((b.x() - a.x()) * (y - a.y()) - (b.y() - a.y()) * (x - a.x()) < 0) return false;
  }
  return true;
}

// Grid cells (row-major indices) whose centres lie inside the silhouette, or the cell under the
// silhouette's centre when it is smaller than a cell.
std::vector<size_t> cells_of(const std::vector<Eigen::Vector2d>& hull, const Rect& clipped,
                             const Camera& cam, const ViewParams& p) {
  const double cw = static_cast<double>(cam.width) / p.grid_cols;
  const double ch = static_cast<double>(cam.height) / p.grid_rows;
  const int c0 = std::clamp(static_cast<int>(std::floor(clipped.x0 / cw)), 0, p.grid_cols - 1);
  const int c1 = std::clamp(static_cast<int>(std::floor(clipped.x1 / cw)), 0, p.grid_cols - 1);
  const int r0 = std::clamp(static_cast<int>(std::floor(clipped.y0 / ch)), 0, p.grid_rows - 1);
  const int r1 = std::clamp(static_cast<int>(std::floor(clipped.y1 / ch)), 0, p.grid_rows - 1);
  std::vector<size_t> out;
  for (int r = r0; r <= r1; ++r)
    for (int c = c0; c <= c1; ++c)
      if (inside_convex(hull, (c + 0.5) * cw, (r + 0.5) * ch))
        out.push_back(static_cast<size_t>(r * p.grid_cols + c));
  if (out.empty()) {
    const int c = std::clamp(static_cast<int>(std::floor(0.5 * (clipped.x0 + clipped.x1) / cw)), 0, p.grid_cols - 1);
    const int r = std::clamp(static_cast<int>(std::floor(0.5 * (clipped.y0 + clipped.y1) / ch)), 0, p.grid_rows - 1);
    out.push_back(static_cast<size_t>(r * p.grid_cols + c));
  }
  return out;
}

}  // namespace

std::vector<ObjectView> compute_visibility(const std::vector<WorldBox>& boxes, const Camera& cam,
                                           const ViewParams& p) {
  std::vector<ObjectView> out(boxes.size());
  std::vector<double> depth(boxes.size(), 0.0);
  std::vector<size_t> order;
  for (size_t i = 0; i < boxes.size(); ++i) {
    if (!boxes[i].present) continue;
    depth[i] = (cam.world_to_camera * boxes[i].center).z();
    order.push_back(i);
  }
  // Near to far; ties keep input order so the result never depends on the sort.
  std::stable_sort(order.begin(), order.end(), [&](size_t a, size_t b) { return depth[a] < depth[b]; });

  std::vector<char> grid(static_cast<size_t>(p.grid_cols * p.grid_rows), 0);
  for (size_t i : order) {
    const WorldBox& b = boxes[i];
    const auto raw = project_world_box(b, cam);
    if (!raw) continue;  // partly behind the camera: neither seen nor (in this model) occluding
    const Rect r = clip(*raw, cam.width, cam.height);
    if (r.area() <= 0) continue;
    const std::vector<size_t> cells = cells_of(silhouette(b, cam), r, cam, p);
    size_t taken = 0;
    for (size_t k : cells) taken += grid[k] ? 1 : 0;
    ObjectView& v = out[i];
    v.covered = static_cast<double>(taken) / static_cast<double>(cells.size());
    v.truncated = raw->area() > 0 ? 1.0 - r.area() / raw->area() : 0.0;
    const auto centre_px = geom::project_camera_point(cam.K, cam.world_to_camera * b.center);
    const bool centre_inside = centre_px && centre_px->x() >= 0 && centre_px->x() < cam.width &&
                               centre_px->y() >= 0 && centre_px->y() < cam.height;
    const double dist = (b.center.head<2>() - p.sensor_xy).norm();
    const bool big_enough = (raw->y1 - raw->y0) >= p.min_box_height_frac * cam.height;
    v.in_view = centre_inside && dist <= p.range && big_enough;
    v.visible = v.in_view && v.covered <= p.max_covered;
    for (size_t k : cells) grid[k] = 1;
  }
  return out;
}

int occluded_state(double covered) { return covered < 0.3 ? 0 : (covered < 0.55 ? 1 : 2); }
int truncated_state(double truncated) { return truncated < 0.05 ? 0 : (truncated < 0.4 ? 1 : 2); }

std::optional<spd::Box2D> label_box_2d(const spd::Intrinsics& k, const geom::Rigid3& lidar_to_camera,
                                       const spd::Label& label, int width, int height) {
  const auto centre = spd::project_to_image(k, lidar_to_camera, label.center);
  if (!centre || centre->x() < 0 || centre->x() >= width || centre->y() < 0 || centre->y() >= height)
    return std::nullopt;
  auto box = spd::project_box(k, lidar_to_camera, label);
  if (!box) return std::nullopt;
  box->xmin = std::clamp(box->xmin, 0.0, static_cast<double>(width));
  box->xmax = std::clamp(box->xmax, 0.0, static_cast<double>(width));
  box->ymin = std::clamp(box->ymin, 0.0, static_cast<double>(height));
  box->ymax = std::clamp(box->ymax, 0.0, static_cast<double>(height));
  return box;
}

}  // namespace covlm::synth
