#include "builder/synth/path.h"

#include <algorithm>
#include <cmath>

#include "builder/geometry/rigid.h"

namespace covlm::synth {

void Path::push(const Eigen::Vector2d& p, double yaw, bool turning) {
  const double s = pts_.empty() ? 0.0 : pts_.back().s + (p - pts_.back().p).norm();
  pts_.push_back({s, p, geom::wrap_angle(yaw), turning});
}

PathPose Path::at(double s) const {
  if (pts_.empty()) return {};
  if (s <= 0.0) return {pts_.front().p, pts_.front().yaw, pts_.front().turning};  // yaw wrapped on push
  if (s >= pts_.back().s) {
    // Past the end: continue straight along the last heading, so agents never freeze.
    const PathPoint& b = pts_.back();
    const double extra = s - b.s;
    return {b.p + extra * Eigen::Vector2d(std::cos(b.yaw), std::sin(b.yaw)), b.yaw, false};
  }
  const auto it = std::upper_bound(pts_.begin(), pts_.end(), s,
                                   [](double v, const PathPoint& q) { return v < q.s; });
  const PathPoint& b = *it;
  const PathPoint& a = *(it - 1);
  const double span = b.s - a.s;
  const double f = span > 0 ? (s - a.s) / span : 0.0;
  const double yaw = a.yaw + f * geom::wrap_angle(b.yaw - a.yaw);
  return {a.p + f * (b.p - a.p), geom::wrap_angle(yaw), f < 0.5 ? a.turning : b.turning};
}

PathBuilder::PathBuilder(const Eigen::Vector2d& start, double yaw, double step)
    : cur_(start), yaw_(yaw), step_(step) {
  path_.push(cur_, yaw_, false);
}

PathBuilder& PathBuilder::line(double length) {
  const Eigen::Vector2d dir(std::cos(yaw_), std::sin(yaw_));
  const Eigen::Vector2d start = cur_;
  const int n = std::max(1, static_cast<int>(std::ceil(length / step_)));
  for (int i = 1; i <= n; ++i) {
    cur_ = start + (length * i / n) * dir;
    path_.push(cur_, yaw_, false);
  }
  return *this;
}

PathBuilder& PathBuilder::arc(double radius, double angle) {
  const double side = angle >= 0 ? 1.0 : -1.0;  // centre to the left for left turns
  const Eigen::Vector2d normal(-std::sin(yaw_), std::cos(yaw_));
  const Eigen::Vector2d centre = cur_ + side * radius * normal;
  const double yaw0 = yaw_;
  const int n = std::max(2, static_cast<int>(std::ceil(radius * std::abs(angle) / step_)));
  for (int i = 1; i <= n; ++i) {
    const double a = angle * i / n;
    const double yaw = yaw0 + a;
    // The position on the circle whose tangent has heading `yaw`.
    const Eigen::Vector2d p = centre - side * radius * Eigen::Vector2d(-std::sin(yaw), std::cos(yaw));
    cur_ = p;
    path_.push(cur_, geom::wrap_angle(yaw), i < n);
  }
  yaw_ = geom::wrap_angle(yaw0 + angle);
  return *this;
}

PathBuilder& PathBuilder::shift(double length, double lateral) {
  const Eigen::Vector2d dir(std::cos(yaw_), std::sin(yaw_));
  const Eigen::Vector2d left(-dir.y(), dir.x());
  const Eigen::Vector2d start = cur_;
  const int n = std::max(2, static_cast<int>(std::ceil(length / step_)));
  for (int i = 1; i <= n; ++i) {
    const double u = static_cast<double>(i) / n;
    const double off = lateral * u * u * (3.0 - 2.0 * u);
    const double slope = lateral * 6.0 * u * (1.0 - u) / length;
    cur_ = start + u * length * dir + off * left;
    path_.push(cur_, geom::wrap_angle(yaw_ + std::atan(slope)), false);
  }
  return *this;
}

namespace {
// Walks the phases, calling f(t_start, duration, v_start, accel) for each interval of constant
// acceleration (clamping to [0, v_max] splits a phase where the speed saturates).
template <typename F>
void for_each_interval(const SpeedProfile& sp, F&& f) {
  double t = 0, v = std::clamp(sp.v0, 0.0, sp.v_max);
  for (const auto& ph : sp.phases) {
    double a = ph.accel, left = ph.duration;
    while (left > 1e-12) {
      double dt = left;
      if (a < 0 && v <= 0) a = 0;
      if (a > 0 && v >= sp.v_max) a = 0;
      if (a < 0) dt = std::min(dt, v / -a);
      if (a > 0) dt = std::min(dt, (sp.v_max - v) / a);
      if (dt <= 1e-12) {
        a = 0;
        continue;
      }
      f(t, dt, v, a);
      v = std::clamp(v + a * dt, 0.0, sp.v_max);
      t += dt;
      left -= dt;
    }
  }
  f(t, 1e18, v, 0.0);  // the tail: constant speed for ever
}
}  // namespace

double SpeedProfile::distance(double t) const {
  if (t <= 0) return s0 + std::clamp(v0, 0.0, v_max) * t;
  double s = s0;
  bool done = false;
  for_each_interval(*this, [&](double ts, double dt, double v, double a) {
    if (done) return;
    const double tau = std::min(dt, t - ts);
    s += v * tau + 0.5 * a * tau * tau;
    if (t <= ts + dt) done = true;
  });
  return s;
}

double SpeedProfile::speed(double t) const {
  if (t <= 0) return std::clamp(v0, 0.0, v_max);
  double out = 0;
  bool done = false;
  for_each_interval(*this, [&](double ts, double dt, double v, double a) {
    if (done) return;
    if (t <= ts + dt) {
      out = v + a * (t - ts);
      done = true;
    }
  });
  return std::clamp(out, 0.0, v_max);
}

}  // namespace covlm::synth
