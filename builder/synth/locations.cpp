#include "builder/synth/locations.h"

namespace covlm::synth {
namespace {

Location make(const std::string& name, double cx, double cy, double heading, int lanes,
              RoadsideMount mount) {
  Location loc;
  loc.layout.name = name;
  loc.layout.center = {cx, cy};
  loc.layout.heading = heading;
  loc.layout.lanes_per_direction = lanes;
  // Stop lines and crosswalks keep the same clearance from the road edge whatever the width.
  const double hw = lanes * loc.layout.lane_width;
  loc.layout.stop_line_offset = hw + 7.0;
  loc.layout.crosswalk_offset = hw + 3.0;
  loc.mount = std::move(mount);
  return loc;
}

}  // namespace

const std::vector<Location>& locations() {
  // World coordinates in the thousands of metres, like the real calibration (format spec
  // §3.3); the roadside ids follow the DAIR-V2X style ("172_18_9_101", "1", "151").
  static const std::vector<Location> kAll = {
      make("yizhuang06", 2636.19, 1745.02, 0.12, 2, {0, 6.5, 0.10, 0.262, "172_18_9_101", "1", "151"}),
      make("yizhuang08", 3190.54, 1208.31, 0.61, 3, {1, 6.8, -0.12, 0.253, "172_18_9_115", "2", "152"}),
      make("yizhuang09", 2108.73, 2311.92, -0.35, 2, {2, 6.2, 0.16, 0.270, "172_18_9_123", "1", "153"}),
      make("yizhuang10", 4012.46, 1580.65, 1.05, 2, {3, 7.0, -0.08, 0.245, "172_18_9_131", "3", "154"}),
      make("yizhuang13", 2871.98, 3020.27, -0.82, 3, {0, 6.6, -0.14, 0.258, "172_18_9_142", "2", "155"}),
      make("yizhuang16", 3555.07, 2655.53, 0.30, 2, {2, 6.4, 0.12, 0.266, "172_18_9_150", "1", "156"}),
  };
  return kAll;
}

const Location& location_for_sequence(int k) {
  const auto& all = locations();
  return all[static_cast<size_t>(k) % all.size()];
}

}  // namespace covlm::synth
