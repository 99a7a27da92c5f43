#include "builder/layers/yaw_flip.h"

#include <cmath>
#include <numbers>

#include "builder/geometry/rigid.h"

namespace covlm {

YawChange yaw_change_without_flips(std::span<const TrackObservation> w) {
  constexpr double kRadToDeg = 180.0 / std::numbers::pi;
  YawChange out;
  if (w.size() < 2) return out;
  const double raw = geom::wrap_angle(w.back().yaw - w.front().yaw) * kRadToDeg;
  const auto max_step_us = static_cast<int64_t>(kYawFlipMaxStepS * 1e6);
  double sum = 0;
  for (size_t i = 1; i < w.size(); ++i) {
    double d = geom::wrap_angle(w[i].yaw - w[i - 1].yaw) * kRadToDeg;
    if (std::abs(d) >= kYawFlipMinDeg && w[i].t_us - w[i - 1].t_us <= max_step_us) {
      d -= d > 0 ? 180.0 : -180.0;
      ++out.flips;
    }
    sum += d;
  }
  // Without a flip the change is first to last, exactly as before.
  out.deg = out.flips > 0 ? geom::wrap_angle(sum / kRadToDeg) * kRadToDeg : raw;
  return out;
}

}  // namespace covlm
