#include "builder/synth/map_json.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <optional>
#include <vector>

#include <nlohmann/json.hpp>

namespace covlm::synth {
namespace {

using Vec2 = Eigen::Vector2d;
using Json = nlohmann::ordered_json;

constexpr int kCoordWidth = 13;      // characters per number, see map_point_string
constexpr double kSampleStep = 2.0;  // metres between centreline points along an arm
constexpr int kConnectorPoints = 11;

std::string fixed_width(double v) {
  char buf[64];
  for (int precision = 8; precision >= 0; --precision) {
    const int n = std::snprintf(buf, sizeof buf, "%.*f", precision, v);
    if (n <= kCoordWidth) return std::string(static_cast<size_t>(kCoordWidth - n), ' ') + buf;
  }
  return buf;  // |v| >= 1e13: no fixed width possible, stay exact
}

Json points_json(const std::vector<Vec2>& pts) {
  Json out = Json::array();
  for (const Vec2& p : pts) out.push_back(map_point_string(p.x(), p.y()));
  return out;
}

double cross(const Vec2& a, const Vec2& b) { return a.x() * b.y() - a.y() * b.x(); }

struct Lane {
  std::string id;
  std::vector<Vec2> centre;  // in the direction of travel
  std::string turn = "NONE";
  bool in_junction = false;
  std::optional<std::string> left, right;
  std::vector<std::string> pred, succ;
};

// Ids: 1AD0K for arm lanes (arm A, D = 0 inbound / 1 outbound, lane K from the centre line
// outwards), 2AB0K for the connector from lane K inbound on arm A to arm B, 30000 for the
// junction and 3100A for arm A's crosswalk.
std::string arm_lane_id(int arm, int dir, int k) { return std::to_string(10000 + 1000 * arm + 100 * dir + k); }
std::string connector_id(int from, int to, int k) { return std::to_string(20000 + 1000 * from + 100 * to + k); }

// A quadratic Bezier from p0 (heading d0) to p2 (heading d2) through the crossing of the two
// headings; a straight line when they are parallel.
std::vector<Vec2> connector_curve(const Vec2& p0, const Vec2& d0, const Vec2& p2, const Vec2& d2) {
  const double den = cross(d0, d2);
  const Vec2 ctrl = std::abs(den) < 1e-9 ? Vec2(0.5 * (p0 + p2)) : Vec2(p0 + (cross(p2 - p0, d2) / den) * d0);
  std::vector<Vec2> out;
  for (int i = 0; i < kConnectorPoints; ++i) {
    const double t = static_cast<double>(i) / (kConnectorPoints - 1);
    out.push_back((1 - t) * (1 - t) * p0 + 2 * (1 - t) * t * ctrl + t * t * p2);
  }
  return out;
}

// Offsets the centreline by +-half to its left (+) or right (-), along each point's normal.
std::vector<Vec2> offset(const std::vector<Vec2>& c, double by) {
  std::vector<Vec2> out;
  for (size_t i = 0; i < c.size(); ++i) {
    const Vec2 t = (c[std::min(i + 1, c.size() - 1)] - c[i == 0 ? 0 : i - 1]).normalized();
    out.push_back(c[i] + by * Vec2(-t.y(), t.x()));
  }
  return out;
}

std::vector<Lane> build_lanes(const RoadLayout& L) {
  const int n = L.lanes_per_direction;
  const double w = L.lane_width;
  const double s0 = L.stop_line_offset;
  const int samples = std::max(2, static_cast<int>(std::ceil((L.arm_length - s0) / kSampleStep)) + 1);
  std::vector<Lane> lanes;
  for (int arm = 0; arm < 4; ++arm) {
    for (int dir = 0; dir < 2; ++dir) {
      for (int k = 0; k < n; ++k) {
        Lane lane;
        lane.id = arm_lane_id(arm, dir, k);
        // Right-hand traffic: inbound lanes lie left of the outward direction (d > 0).
        const double d = (dir == 0 ? 1.0 : -1.0) * (k + 0.5) * w;
        for (int i = 0; i < samples; ++i) {
          const double f = static_cast<double>(i) / (samples - 1);
          const double s = dir == 0 ? L.arm_length - f * (L.arm_length - s0) : s0 + f * (L.arm_length - s0);
          lane.centre.push_back(arm_point(L, arm, s, d));
        }
        if (k > 0) lane.left = arm_lane_id(arm, dir, k - 1);
        if (k + 1 < n) lane.right = arm_lane_id(arm, dir, k + 1);
        lanes.push_back(std::move(lane));
      }
    }
  }
  // Connectors. Heading inbound on arm a, a left turn leaves by arm a+3, a right turn by a+1.
  struct Turn {
    int offset;
    const char* name;
  };
  for (int from = 0; from < 4; ++from) {
    for (const Turn& turn : {Turn{2, "NONE"}, Turn{3, "LEFT"}, Turn{1, "RIGHT"}}) {
      const int to = (from + turn.offset) % 4;
      for (int k = 0; k < n; ++k) {
        if (turn.offset == 3 && k != 0) continue;
        if (turn.offset == 1 && k != n - 1) continue;
        Lane lane;
        lane.id = connector_id(from, to, k);
        lane.turn = turn.name;
        lane.in_junction = true;
        lane.centre = connector_curve(arm_point(L, from, s0, (k + 0.5) * w), -arm_direction(L, from),
                                      arm_point(L, to, s0, -(k + 0.5) * w), arm_direction(L, to));
        lane.pred.push_back(arm_lane_id(from, 0, k));
        lane.succ.push_back(arm_lane_id(to, 1, k));
        lanes.push_back(std::move(lane));
      }
    }
  }
  // Link the arm lanes to the connectors that leave or enter them.
  for (const Lane& c : lanes) {
    if (!c.in_junction) continue;
    for (Lane& a : lanes) {
      if (a.id == c.pred.front()) a.succ.push_back(c.id);
      if (a.id == c.succ.front()) a.pred.push_back(c.id);
    }
  }
  return lanes;
}

Json nullable(const std::optional<std::string>& id) { return id ? Json(*id) : Json(nullptr); }

}  // namespace

std::string map_point_string(double x, double y) {
  return "(" + fixed_width(x) + ", " + fixed_width(y) + ")";
}

std::string map_json(const RoadLayout& layout) {
  const double hw = road_half_width(layout);
  Json lanes = Json::object();
  for (const Lane& lane : build_lanes(layout)) {
    const double half = layout.lane_width / 2;
    Json j = Json::object();
    j["left_boundary"] = points_json(offset(lane.centre, half));
    j["right_boundary"] = points_json(offset(lane.centre, -half));
    j["centerline"] = points_json(lane.centre);
    j["lane_type"] = "CITY_DRIVING";
    j["has_traffic_control"] = true;
    j["turn_direction"] = lane.turn;
    j["is_intersection"] = lane.in_junction;
    j["l_neighbor_id"] = nullable(lane.left);
    j["r_neighbor_id"] = nullable(lane.right);
    j["predecessors"] = lane.pred;
    j["successors"] = lane.succ;
    lanes[lane.id] = std::move(j);
  }

  // The junction spans the road between the four stop lines: an octagon, counter-clockwise.
  std::vector<Vec2> junction;
  for (int arm = 0; arm < 4; ++arm) {
    junction.push_back(arm_point(layout, arm, layout.stop_line_offset, -hw));
    junction.push_back(arm_point(layout, arm, layout.stop_line_offset, hw));
  }
  Json crosswalks = Json::object();
  for (int arm = 0; arm < 4; ++arm) {
    const double c0 = layout.crosswalk_offset - layout.crosswalk_width / 2;
    const double c1 = layout.crosswalk_offset + layout.crosswalk_width / 2;
    crosswalks[std::to_string(31000 + arm)] = {
        {"polygon", points_json({arm_point(layout, arm, c0, -hw), arm_point(layout, arm, c1, -hw),
                                 arm_point(layout, arm, c1, hw), arm_point(layout, arm, c0, hw)})}};
  }
  Json out = Json::object();
  out["LANE"] = std::move(lanes);
  out["JUNCTION"] = {{"30000", {{"polygon", points_json(junction)}}}};
  out["CROSSWALK"] = std::move(crosswalks);
  return out.dump();
}

}  // namespace covlm::synth
