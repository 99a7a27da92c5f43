#include "builder/synth/render.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <initializer_list>
#include <numbers>
#include <vector>

#include <opencv2/imgproc.hpp>

namespace covlm::synth {
namespace {

using Vec2 = Eigen::Vector2d;
using Vec3 = Eigen::Vector3d;

constexpr double kNearZ = 0.1;       // the min depth of geom::project_camera_point
constexpr int kShift = 4;            // sub-pixel bits handed to OpenCV's fills and lines
constexpr double kFixedScale = 16.0;  // 2^kShift
constexpr double kGuard = 32.0;      // pixels kept beyond the image edge, so 2D clip edges stay unseen
constexpr double kAmbient = 0.45;
constexpr double kDiffuse = 0.55;

// All colours are BGR, as cv::Mat CV_8UC3 stores them.
const cv::Scalar kSkyZenith(205, 150, 95);
const cv::Scalar kSkyHorizon(235, 222, 210);
const cv::Scalar kGroundFar(150, 168, 160);   // hazy ground near the horizon
const cv::Scalar kGroundMid(95, 130, 110);
const cv::Scalar kGroundNear(70, 115, 85);    // grass verge
const cv::Scalar kAsphalt(78, 80, 82);
const cv::Scalar kSidewalk(150, 156, 162);
const cv::Scalar kWhitePaint(225, 228, 230);
const cv::Scalar kYellowPaint(40, 185, 225);
const cv::Scalar kPoleGrey(105, 108, 112);
const cv::Scalar kSignalBody(35, 35, 38);
const cv::Scalar kLampOff(55, 55, 55);
const cv::Scalar kLampRed(40, 40, 250);
const cv::Scalar kLampGreen(130, 245, 70);
const cv::Scalar kWindow(70, 55, 45);
const cv::Scalar kTyre(28, 28, 30);

cv::Scalar scaled(const cv::Scalar& c, double f) { return {c[0] * f, c[1] * f, c[2] * f}; }

// lowbias32 (Chris Wellons): a small stable hash, so colours never depend on a library's RNG.
uint32_t mix32(uint32_t x) {
  x ^= x >> 16;
  x *= 0x7feb352dU;
  x ^= x >> 15;
  x *= 0x846ca68bU;
  x ^= x >> 16;
  return x;
}

template <size_t N>
const cv::Scalar& pick(const std::array<cv::Scalar, N>& palette, uint32_t h) {
  return palette[h % N];
}

// ---- clipping and drawing of world polygons -------------------------------------------------

struct View {
  cv::Mat& img;
  const Camera& cam;
  Vec3 position;  // camera centre in the world, for back-face tests
  double xmin, ymin, xmax, ymax;
  // Scratch reused across polygons; a View lives on one thread.
  std::vector<Vec3> cam_pts, clipped;
  std::vector<Vec2> px, px_tmp;
  std::vector<cv::Point> fixed;
};

Vec2 project(const Eigen::Matrix3d& K, const Vec3& p_cam) {
  const Vec3 uvw = K * p_cam;
  return {uvw.x() / uvw.z(), uvw.y() / uvw.z()};
}

cv::Point to_fixed(const Vec2& p) {
  return {static_cast<int>(std::lround(p.x() * kFixedScale)),
          static_cast<int>(std::lround(p.y() * kFixedScale))};
}

// Sutherland-Hodgman against z >= kNearZ in camera coordinates. Without it a polygon that
// crosses the camera plane projects its hidden vertices mirrored through the image centre.
void clip_near(const std::vector<Vec3>& in, std::vector<Vec3>& out) {
  out.clear();
  const size_t n = in.size();
  for (size_t i = 0; i < n; ++i) {
    const Vec3& a = in[i];
    const Vec3& b = in[(i + 1) % n];
    const bool a_in = a.z() >= kNearZ;
    const bool b_in = b.z() >= kNearZ;
    if (a_in) out.push_back(a);
    if (a_in != b_in) {
      Vec3 p = a + ((kNearZ - a.z()) / (b.z() - a.z())) * (b - a);
      p.z() = kNearZ;
      out.push_back(p);
    }
  }
}

// One Sutherland-Hodgman pass in the image plane, keeping p[axis] on the `keep_above` side of
// `bound`. Clipping to a guard rectangle keeps fixed-point coordinates far from int overflow
// (a vertex at z = 0.1 can land millions of pixels away).
void clip_half(const std::vector<Vec2>& in, std::vector<Vec2>& out, int axis, double bound,
               bool keep_above) {
  out.clear();
  const size_t n = in.size();
  const auto inside = [&](const Vec2& p) { return keep_above ? p[axis] >= bound : p[axis] <= bound; };
  for (size_t i = 0; i < n; ++i) {
    const Vec2& a = in[i];
    const Vec2& b = in[(i + 1) % n];
    const bool a_in = inside(a);
    const bool b_in = inside(b);
    if (a_in) out.push_back(a);
    if (a_in != b_in) {
      Vec2 p = a + ((bound - a[axis]) / (b[axis] - a[axis])) * (b - a);
      p[axis] = bound;
      out.push_back(p);
    }
  }
}

// Fills a convex world polygon (clipping keeps it convex).
void fill_world_polygon(View& v, std::initializer_list<Vec3> world, const cv::Scalar& colour) {
  v.cam_pts.clear();
  for (const Vec3& p : world) {
    v.cam_pts.push_back(v.cam.world_to_camera * p);
    if (!v.cam_pts.back().allFinite()) return;  // a NaN pose draws nothing rather than garbage
  }
  clip_near(v.cam_pts, v.clipped);
  if (v.clipped.size() < 3) return;
  v.px.clear();
  for (const Vec3& p : v.clipped) v.px.push_back(project(v.cam.K, p));
  clip_half(v.px, v.px_tmp, 0, v.xmin, true);
  clip_half(v.px_tmp, v.px, 0, v.xmax, false);
  clip_half(v.px, v.px_tmp, 1, v.ymin, true);
  clip_half(v.px_tmp, v.px, 1, v.ymax, false);
  if (v.px.size() < 3) return;
  v.fixed.clear();
  for (const Vec2& p : v.px) v.fixed.push_back(to_fixed(p));
  cv::fillConvexPoly(v.img, v.fixed.data(), static_cast<int>(v.fixed.size()), colour, cv::LINE_AA,
                     kShift);
}

// A world segment, clipped to the near plane and then (Liang-Barsky) to the guard rectangle.
void draw_world_segment(View& v, const Vec3& a_world, const Vec3& b_world, const cv::Scalar& colour) {
  Vec3 a = v.cam.world_to_camera * a_world;
  Vec3 b = v.cam.world_to_camera * b_world;
  if (!a.allFinite() || !b.allFinite() || (a.z() < kNearZ && b.z() < kNearZ)) return;
  if (a.z() < kNearZ) a = a + ((kNearZ - a.z()) / (b.z() - a.z())) * (b - a);
  if (b.z() < kNearZ) b = b + ((kNearZ - b.z()) / (a.z() - b.z())) * (a - b);
  const Vec2 pa = project(v.cam.K, a);
  const Vec2 d = project(v.cam.K, b) - pa;
  double t0 = 0.0, t1 = 1.0;
  const auto keep = [&](double p, double q) {  // the part with p * t <= q
    if (p == 0.0) return q >= 0.0;
    const double r = q / p;
    if (p < 0.0) {
      if (r > t1) return false;
      t0 = std::max(t0, r);
    } else {
      if (r < t0) return false;
      t1 = std::min(t1, r);
    }
    return true;
  };
  if (!keep(-d.x(), pa.x() - v.xmin) || !keep(d.x(), v.xmax - pa.x()) ||
      !keep(-d.y(), pa.y() - v.ymin) || !keep(d.y(), v.ymax - pa.y()))
    return;
  cv::line(v.img, to_fixed(pa + t0 * d), to_fixed(pa + t1 * d), colour, 1, cv::LINE_AA, kShift);
}

// ---- sky and ground --------------------------------------------------------------------------

// Image row of the horizon: the vanishing point of the camera's horizontal viewing direction.
double horizon_row(const Camera& cam) {
  const Eigen::Matrix3d& R = cam.world_to_camera.R;
  const Vec3 forward = R.transpose() * Vec3::UnitZ();
  const Vec3 flat(forward.x(), forward.y(), 0.0);
  if (flat.norm() < 1e-9) return forward.z() < 0 ? -1e9 : 1e9;  // straight down / up
  const Vec3 d = R * flat.normalized();
  if (d.z() < 1e-9) return forward.z() < 0 ? -1e9 : 1e9;
  return project(cam.K, d).y();
}

// One setTo per row: cheap (~1 ms at 1080p) and needs no shared cache.
void draw_sky(cv::Mat& img, const Camera& cam) {
  const double horizon = horizon_row(cam);
  const double span = 0.6 * cam.height;
  for (int r = 0; r < img.rows; ++r) {
    const double t = std::clamp((horizon - r) / span, 0.0, 1.0);
    img.row(r).setTo(scaled(kSkyHorizon, 1.0 - t) + scaled(kSkyZenith, t));
  }
}

Vec3 ground(const Vec2& xy) { return {xy.x(), xy.y(), 0.0}; }

// A rectangle on the ground in arm coordinates: s along the arm, d to its left.
void fill_arm_rect(View& v, const RoadLayout& L, int arm, double s0, double s1, double d0,
                   double d1, const cv::Scalar& colour) {
  fill_world_polygon(v,
                     {ground(arm_point(L, arm, s0, d0)), ground(arm_point(L, arm, s1, d0)),
                      ground(arm_point(L, arm, s1, d1)), ground(arm_point(L, arm, s0, d1))},
                     colour);
}

// A dashed line along an arm: dashes of `dash` metres every `period` metres from s0 to s1.
void fill_dashes(View& v, const RoadLayout& L, int arm, double s0, double s1, double d0, double d1,
                 double dash, double period) {
  for (double s = s0; s < s1; s += period)
    fill_arm_rect(v, L, arm, s, std::min(s + dash, s1), d0, d1, kWhitePaint);
}

void draw_ground_and_road(View& v, const RoadLayout& L) {
  // Concentric squares of ground, hazier with distance, so the horizon fades into the sky.
  for (const auto& [half, colour] : {std::pair{1500.0, kGroundFar}, std::pair{600.0, kGroundMid},
                                     std::pair{250.0, kGroundNear}})
    fill_arm_rect(v, L, 0, -half, half, -half, half, colour);

  const double hw = road_half_width(L);
  const double sw = L.sidewalk_width;
  const double far = L.arm_length;
  const double stop = L.stop_line_offset;
  for (int arm = 0; arm < 4; ++arm) {
    fill_arm_rect(v, L, arm, hw, far, hw, hw + sw, kSidewalk);
    fill_arm_rect(v, L, arm, hw, far, -hw - sw, -hw, kSidewalk);
  }
  fill_arm_rect(v, L, 0, -hw, hw, -hw, hw, kAsphalt);  // the junction box
  for (int arm = 0; arm < 4; ++arm) fill_arm_rect(v, L, arm, hw, far, -hw, hw, kAsphalt);

  constexpr double kLine = 0.15;
  for (int arm = 0; arm < 4; ++arm) {
    // Double yellow centre line and solid edge lines, from the stop line outwards.
    fill_arm_rect(v, L, arm, stop, far, 0.1, 0.1 + kLine, kYellowPaint);
    fill_arm_rect(v, L, arm, stop, far, -0.1 - kLine, -0.1, kYellowPaint);
    fill_arm_rect(v, L, arm, stop, far, hw - 0.3 - kLine, hw - 0.3, kWhitePaint);
    fill_arm_rect(v, L, arm, stop, far, -hw + 0.3, -hw + 0.3 + kLine, kWhitePaint);
    // Lane dividers: solid on the 30 m approach to the stop line, dashed beyond.
    const double solid_end = std::min(far, stop + 30.0);
    for (int k = 1; k < L.lanes_per_direction; ++k) {
      for (double sign : {1.0, -1.0}) {
        const double d = sign * k * L.lane_width;
        fill_arm_rect(v, L, arm, stop, solid_end, d - kLine / 2, d + kLine / 2, kWhitePaint);
        fill_dashes(v, L, arm, solid_end + 3.0, far, d - kLine / 2, d + kLine / 2, 3.0, 9.0);
      }
    }
    // Stop line across the inbound lanes (inbound traffic keeps right, on d > 0).
    fill_arm_rect(v, L, arm, stop - 0.2, stop + 0.2, 0.1, hw - 0.3, kWhitePaint);
    // Zebra crossing: stripes along the arm, 0.5 m wide with 0.5 m gaps, across the road.
    const double c0 = L.crosswalk_offset - L.crosswalk_width / 2;
    const double c1 = L.crosswalk_offset + L.crosswalk_width / 2;
    for (double d = -hw + 0.5; d + 0.5 <= hw - 0.25; d += 1.0)
      fill_arm_rect(v, L, arm, c0, c1, d, d + 0.5, kWhitePaint);
  }
}

// ---- cuboids ---------------------------------------------------------------------------------

enum Face : int { kFront, kBack, kLeft, kRight, kTop, kBottom };  // +x, -x, +y, -y, +z, -z

// A rectangle painted on a face, in the face's (u, v) unit square.
struct Decal {
  int face;
  double u0, u1, v0, v1;
  cv::Scalar colour;
  bool emissive = false;  // lamps keep their colour in shade
};

struct Cuboid {
  Vec3 c;
  double l, w, h, yaw;
  std::array<cv::Scalar, 6> face_colour;
  cv::Scalar outline;
  std::vector<Decal> decals;
  double depth = 0;  // camera z of the centre, for the painter's sort
};

Cuboid plain_cuboid(const Vec3& c, double l, double w, double h, double yaw, const cv::Scalar& colour) {
  Cuboid b{c, l, w, h, yaw, {}, scaled(colour, 0.4), {}, 0.0};
  b.face_colour.fill(colour);
  return b;
}

void add_decal(Cuboid& b, std::initializer_list<int> faces, double u0, double u1, double v0,
               double v1, const cv::Scalar& colour, bool emissive = false) {
  for (int f : faces) b.decals.push_back({f, u0, u1, v0, v1, colour, emissive});
}

// A face in the object frame: origin corner, the u and v edges, outward normal. Vertical
// faces have v up; side faces have u from the back to the front of the object; the front and
// back faces have u running left to right as seen from outside.
struct FaceFrame {
  Vec3 o, u, v, n;
};

FaceFrame face_frame(int face, double l, double w, double h) {
  const double x = l / 2, y = w / 2, z = h / 2;
  switch (face) {
    case kFront: return {Vec3(x, -y, -z), Vec3(0, w, 0), Vec3(0, 0, h), Vec3(1, 0, 0)};
    case kBack: return {Vec3(-x, y, -z), Vec3(0, -w, 0), Vec3(0, 0, h), Vec3(-1, 0, 0)};
    case kLeft: return {Vec3(-x, y, -z), Vec3(l, 0, 0), Vec3(0, 0, h), Vec3(0, 1, 0)};
    case kRight: return {Vec3(-x, -y, -z), Vec3(l, 0, 0), Vec3(0, 0, h), Vec3(0, -1, 0)};
    case kTop: return {Vec3(-x, -y, z), Vec3(l, 0, 0), Vec3(0, w, 0), Vec3(0, 0, 1)};
    default: return {Vec3(-x, -y, -z), Vec3(l, 0, 0), Vec3(0, w, 0), Vec3(0, 0, -1)};
  }
}

// The two faces meeting at each edge between geom::box_corners indices a and b. Corner index
// bits: 4 = -x, 2 = -y, 1 = bottom (the loop order of box_corners).
struct Edge {
  int a, b, f1, f2;
};

std::array<Edge, 12> box_edges() {
  std::array<Edge, 12> e{};
  size_t n = 0;
  for (int i : {0, 1, 2, 3})  // along x
    e[n++] = {i, i | 4, (i & 2) ? kRight : kLeft, (i & 1) ? kBottom : kTop};
  for (int i : {0, 1, 4, 5})  // along y
    e[n++] = {i, i | 2, (i & 4) ? kBack : kFront, (i & 1) ? kBottom : kTop};
  for (int i : {0, 2, 4, 6})  // along z
    e[n++] = {i, i | 1, (i & 4) ? kBack : kFront, (i & 2) ? kRight : kLeft};
  return e;
}

// A fixed sun, high in the south-east: one shade per face from Lambert's law.
const Vec3 kLight = Vec3(0.3, -0.5, 0.8).normalized();

void draw_cuboid(View& v, const Cuboid& b) {
  const Eigen::Matrix3d R = geom::rot_z(b.yaw);
  std::array<bool, 6> visible{};
  std::array<double, 6> shade{};
  const auto at = [&](const FaceFrame& f, double s, double t) { return Vec3(b.c + R * (f.o + s * f.u + t * f.v)); };
  for (int face = 0; face < 6; ++face) {
    const FaceFrame f = face_frame(face, b.l, b.w, b.h);
    const Vec3 n = R * f.n;
    const size_t i = static_cast<size_t>(face);
    visible[i] = n.dot(v.position - at(f, 0.5, 0.5)) > 0.0;
    if (!visible[i]) continue;
    shade[i] = kAmbient + kDiffuse * std::max(0.0, n.dot(kLight));
    fill_world_polygon(v, {at(f, 0, 0), at(f, 1, 0), at(f, 1, 1), at(f, 0, 1)},
                       scaled(b.face_colour[i], shade[i]));
  }
  for (const Decal& d : b.decals) {
    const size_t i = static_cast<size_t>(d.face);
    if (!visible[i]) continue;
    const FaceFrame f = face_frame(d.face, b.l, b.w, b.h);
    fill_world_polygon(v, {at(f, d.u0, d.v0), at(f, d.u1, d.v0), at(f, d.u1, d.v1), at(f, d.u0, d.v1)},
                       d.emissive ? d.colour : scaled(d.colour, shade[i]));
  }
  static const std::array<Edge, 12> kEdges = box_edges();
  const auto corners = geom::box_corners(b.c, b.l, b.w, b.h, b.yaw);
  for (const Edge& e : kEdges)
    if (visible[static_cast<size_t>(e.f1)] || visible[static_cast<size_t>(e.f2)])
      draw_world_segment(v, corners[static_cast<size_t>(e.a)], corners[static_cast<size_t>(e.b)], b.outline);
}

// ---- what each class looks like ----------------------------------------------------------------

const std::array<cv::Scalar, 14> kCarPaint = {{
    {235, 235, 232}, {238, 238, 236}, {228, 230, 232}, {190, 190, 186}, {175, 176, 178},
    {120, 120, 118}, {38, 38, 40},    {30, 30, 34},    {110, 60, 35},   {40, 40, 175},
    {165, 110, 55},  {150, 180, 200}, {60, 90, 45},    {45, 35, 110}}};
const std::array<cv::Scalar, 5> kBusPaint = {
    {{70, 150, 60}, {160, 110, 40}, {60, 60, 190}, {220, 220, 215}, {40, 170, 220}}};
const std::array<cv::Scalar, 5> kCargoPaint = {
    {{210, 210, 205}, {150, 150, 150}, {140, 90, 40}, {60, 120, 60}, {200, 200, 190}}};
const std::array<cv::Scalar, 10> kShirt = {
    {{40, 40, 180}, {170, 110, 50}, {235, 235, 235}, {40, 40, 40}, {60, 160, 60},
     {40, 180, 230}, {130, 60, 120}, {150, 150, 150}, {90, 60, 30}, {180, 140, 200}}};
const std::array<cv::Scalar, 5> kTrousers = {
    {{60, 40, 30}, {40, 40, 40}, {110, 90, 70}, {90, 110, 130}, {70, 70, 75}}};
const std::array<cv::Scalar, 4> kSkin = {{{150, 180, 225}, {120, 155, 200}, {140, 170, 215}, {95, 125, 165}}};
const cv::Scalar kHair(30, 30, 35);
const cv::Scalar kConeOrange(20, 110, 245);
const cv::Scalar kHeadlight(215, 240, 250);
const cv::Scalar kTaillight(40, 40, 170);

// Wheels on both sides at the given u ranges, plus a dark skirt along the bottom.
void add_running_gear(Cuboid& b, std::initializer_list<double> wheel_centres, double wheel_u,
                      double wheel_v) {
  add_decal(b, {kLeft, kRight, kFront, kBack}, 0.0, 1.0, 0.0, 0.08, kTyre);
  for (double u : wheel_centres)
    add_decal(b, {kLeft, kRight}, u - wheel_u / 2, u + wheel_u / 2, 0.0, wheel_v, kTyre);
}

void add_lamps(Cuboid& b, double v0, double v1) {
  add_decal(b, {kFront}, 0.06, 0.2, v0, v1, kHeadlight, true);
  add_decal(b, {kFront}, 0.8, 0.94, v0, v1, kHeadlight, true);
  add_decal(b, {kBack}, 0.06, 0.18, v0, v1, kTaillight);
  add_decal(b, {kBack}, 0.82, 0.94, v0, v1, kTaillight);
}

Cuboid person_cuboid(const RenderObject& o, uint32_t h, bool riding) {
  const cv::Scalar& shirt = pick(kShirt, h);
  Cuboid b = plain_cuboid(o.center_world, o.l, o.w, o.h, o.yaw_world, shirt);
  const cv::Scalar& skin = pick(kSkin, mix32(h ^ 0x51ed27u));
  if (riding) {
    // The bicycle or motorcycle below, the rider above, a helmet on top.
    add_decal(b, {kFront, kBack, kLeft, kRight}, 0.0, 1.0, 0.0, 0.45, cv::Scalar(50, 50, 55));
    add_decal(b, {kLeft, kRight}, 0.02, 0.3, 0.0, 0.3, kTyre);
    add_decal(b, {kLeft, kRight}, 0.7, 0.98, 0.0, 0.3, kTyre);
    const cv::Scalar& helmet = pick(kShirt, mix32(h ^ 0x9e3779b9u));
    add_decal(b, {kFront, kBack, kLeft, kRight}, 0.0, 1.0, 0.86, 1.0, helmet);
    b.face_colour[kTop] = helmet;
  } else {
    add_decal(b, {kFront, kBack, kLeft, kRight}, 0.0, 1.0, 0.0, 0.47,
              pick(kTrousers, mix32(h ^ 0x2545f491u)));
    add_decal(b, {kFront, kLeft, kRight}, 0.0, 1.0, 0.86, 1.0, skin);
    add_decal(b, {kBack}, 0.0, 1.0, 0.86, 1.0, kHair);
    add_decal(b, {kFront, kLeft, kRight}, 0.0, 1.0, 0.95, 1.0, kHair);
    b.face_colour[kTop] = kHair;
  }
  return b;
}

Cuboid object_cuboid(const RenderObject& o) {
  using spd::ObjectClass;
  const uint32_t h = mix32(static_cast<uint32_t>(o.colour_seed) * 2654435761U +
                           static_cast<uint32_t>(o.type));
  switch (o.type) {
    case ObjectClass::Car: {
      Cuboid b = plain_cuboid(o.center_world, o.l, o.w, o.h, o.yaw_world, pick(kCarPaint, h));
      add_decal(b, {kLeft, kRight}, 0.22, 0.78, 0.55, 0.88, kWindow);
      add_decal(b, {kFront}, 0.08, 0.92, 0.56, 0.9, kWindow);
      add_decal(b, {kBack}, 0.1, 0.9, 0.6, 0.88, kWindow);
      add_running_gear(b, {0.2, 0.8}, 0.17, 0.32);
      add_lamps(b, 0.36, 0.46);
      return b;
    }
    case ObjectClass::Van: {
      Cuboid b = plain_cuboid(o.center_world, o.l, o.w, o.h, o.yaw_world, pick(kCarPaint, h));
      add_decal(b, {kLeft, kRight}, 0.1, 0.85, 0.55, 0.88, kWindow);
      add_decal(b, {kFront}, 0.06, 0.94, 0.55, 0.92, kWindow);
      add_decal(b, {kBack}, 0.1, 0.9, 0.6, 0.88, kWindow);
      add_running_gear(b, {0.17, 0.83}, 0.14, 0.28);
      add_lamps(b, 0.3, 0.4);
      return b;
    }
    case ObjectClass::Bus: {
      Cuboid b = plain_cuboid(o.center_world, o.l, o.w, o.h, o.yaw_world, pick(kBusPaint, h));
      add_decal(b, {kLeft, kRight}, 0.04, 0.96, 0.42, 0.85, kWindow);
      add_decal(b, {kFront}, 0.05, 0.95, 0.35, 0.92, kWindow);
      add_decal(b, {kBack}, 0.1, 0.9, 0.55, 0.85, kWindow);
      add_running_gear(b, {0.16, 0.78}, 0.09, 0.22);
      add_lamps(b, 0.12, 0.2);
      return b;
    }
    case ObjectClass::Truck: {
      const cv::Scalar& cab = pick(kBusPaint, mix32(h ^ 0x68e31da4u));
      Cuboid b = plain_cuboid(o.center_world, o.l, o.w, o.h, o.yaw_world, pick(kCargoPaint, h));
      b.face_colour[kFront] = cab;
      add_decal(b, {kLeft, kRight}, 0.8, 1.0, 0.0, 0.75, cab);
      add_decal(b, {kLeft, kRight}, 0.85, 0.97, 0.45, 0.7, kWindow);
      add_decal(b, {kFront}, 0.06, 0.94, 0.42, 0.7, kWindow);
      add_running_gear(b, {0.12, 0.24, 0.88}, 0.09, 0.2);
      add_lamps(b, 0.14, 0.22);
      return b;
    }
    case ObjectClass::Pedestrian:
    case ObjectClass::Barrowlist:
      return person_cuboid(o, h, false);
    case ObjectClass::Cyclist:
    case ObjectClass::Motorcyclist:
    case ObjectClass::Tricyclist:
      return person_cuboid(o, h, true);
    case ObjectClass::TrafficCone: {
      Cuboid b = plain_cuboid(o.center_world, o.l, o.w, o.h, o.yaw_world, kConeOrange);
      add_decal(b, {kFront, kBack, kLeft, kRight}, 0.0, 1.0, 0.45, 0.65, kWhitePaint);
      add_decal(b, {kFront, kBack, kLeft, kRight}, 0.0, 1.0, 0.0, 0.08, kTyre);
      return b;
    }
  }
  return plain_cuboid(o.center_world, o.l, o.w, o.h, o.yaw_world, kPoleGrey);
}

// One signal per approach, on the far side of the junction: a pole on the corner to the
// approaching driver's right, a mast arm over the road, a horizontal head facing the driver.
void add_signals(const RoadLayout& L, double signal_phase, std::vector<Cuboid>& out) {
  const double hw = road_half_width(L);
  const double s = L.crosswalk_offset + L.crosswalk_width / 2 + 1.0;
  const double d_pole = -(hw + std::min(0.8, L.sidewalk_width / 2));
  const double d_end = -0.2 * hw;
  const double d_head = -0.5 * hw;
  const bool phase_green = signal_phase >= 0.5;
  for (int approach = 0; approach < 4; ++approach) {
    const int arm = (approach + 2) % 4;
    const double yaw = arm_yaw(L, arm);
    const auto at = [&](double d, double z) { return Vec3(ground(arm_point(L, arm, s, d)) + Vec3(0, 0, z)); };
    out.push_back(plain_cuboid(at(d_pole, 3.0), 0.22, 0.22, 6.0, yaw, kPoleGrey));
    out.push_back(plain_cuboid(at(0.5 * (d_pole + d_end), 5.8), d_end - d_pole, 0.16, 0.16,
                               yaw + std::numbers::pi / 2, kPoleGrey));
    Cuboid head = plain_cuboid(at(d_head, 5.45), 0.3, 1.2, 0.42, yaw + std::numbers::pi, kSignalBody);
    const bool green = (approach % 2 == 0) == phase_green;
    add_decal(head, {kFront}, 0.07, 0.29, 0.15, 0.85, green ? kLampOff : kLampRed, true);
    add_decal(head, {kFront}, 0.39, 0.61, 0.15, 0.85, kLampOff, true);
    add_decal(head, {kFront}, 0.71, 0.93, 0.15, 0.85, green ? kLampGreen : kLampOff, true);
    out.push_back(std::move(head));
  }
}

}  // namespace

geom::Rigid3 world_to_camera_looking(const Eigen::Vector3d& position, double yaw, double pitch_down) {
  const Vec3 forward(std::cos(yaw) * std::cos(pitch_down), std::sin(yaw) * std::cos(pitch_down),
                     -std::sin(pitch_down));
  const Vec3 right(std::sin(yaw), -std::cos(yaw), 0.0);
  const Vec3 down = forward.cross(right);
  Eigen::Matrix3d R;  // rows: the camera axes in world coordinates
  R.row(0) = right.transpose();
  R.row(1) = down.transpose();
  R.row(2) = forward.transpose();
  return {R, -(R * position)};
}

cv::Mat render_view(const RoadLayout& layout, const std::vector<RenderObject>& objects,
                    const Camera& camera, double signal_phase) {
  cv::Mat img(camera.height, camera.width, CV_8UC3);
  View v{img,
         camera,
         camera.world_to_camera.inverse().t,
         -kGuard,
         -kGuard,
         camera.width - 1 + kGuard,
         camera.height - 1 + kGuard,
         {}, {}, {}, {}, {}};
  draw_sky(img, camera);
  draw_ground_and_road(v, layout);

  std::vector<Cuboid> boxes;
  boxes.reserve(objects.size() + 12);
  add_signals(layout, signal_phase, boxes);
  for (const RenderObject& o : objects) boxes.push_back(object_cuboid(o));
  for (Cuboid& b : boxes) b.depth = (camera.world_to_camera * b.c).z();
  // Painter's algorithm: far to near by the depth of each centre; stable, so ties keep input
  // order and the picture never depends on the sort implementation.
  std::vector<size_t> order(boxes.size());
  for (size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::stable_sort(order.begin(), order.end(),
                   [&](size_t a, size_t b) { return boxes[a].depth > boxes[b].depth; });
  for (size_t i : order) draw_cuboid(v, boxes[i]);
  return img;
}

}  // namespace covlm::synth
