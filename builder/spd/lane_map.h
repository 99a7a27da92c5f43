// The lanes of an SPD vector map (maps/{intersection_loc}.json, format spec §5.7) as polygons,
// indexed for point queries: which lanes contain a world point. A real map is tens of MB of
// JSON per intersection, so it is read once per build, every lane is checked, and only the
// lanes that reach into the area asked for are kept as polygons.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "builder/spd/types.h"

namespace covlm::spd {

struct LanePolygon {
  std::string id;
  std::string lane_type;              // CITY_DRIVING, LEFT_TURN_WAITING_ZONE, EMERGENCY_LANE, ...
  std::vector<Eigen::Vector2d> ring;  // the left boundary, then the right boundary reversed
  Eigen::AlignedBox2d box;
};

struct LaneMap {
  std::string file;  // as named in problems: relative to the dataset root ("maps/x.json")
  std::string sha256;  // of the file's bytes; empty when it could not be read
  int lanes_in_file = 0;
  std::vector<LanePolygon> lanes;  // the lanes whose box meets the area asked for
  // Anything wrong with the file or any of its lanes (file, JSON path with the lane id, what
  // was expected). A map with problems is not used: a lane that cannot be placed might be the
  // one a queried point lies in.
  std::vector<Problem> problems;
  double read_seconds = 0;
  bool usable() const { return problems.empty(); }
};

// Reads `path` (named `display_name` in problems). Never throws on bad content: a missing,
// unreadable or malformed file, or a lane with fewer than two points in a boundary, a point
// that is not "(x, y)" or a coordinate that is not finite, is a problem.
LaneMap read_lane_map(const std::filesystem::path& path, const std::string& display_name,
                      const Eigen::AlignedBox2d& keep_area);

// "(x, y)" -> x, y; splits on the comma (the reference loader's fixed offsets assume
// fixed-width numbers). False unless both are finite numbers.
bool parse_map_point(std::string_view s, Eigen::Vector2d& out);

// Even-odd rule; a point on an edge may fall either way.
bool polygon_contains(const std::vector<Eigen::Vector2d>& ring, const Eigen::Vector2d& p);

// A uniform grid over the lanes: each cell lists the lanes whose box meets it, so a query tests
// only the few polygons near the point.
class LaneIndex {
 public:
  explicit LaneIndex(std::vector<LanePolygon> lanes);
  // The lanes that contain p, in map order.
  std::vector<const LanePolygon*> lanes_at(const Eigen::Vector2d& p) const;
  size_t size() const { return lanes_.size(); }

 private:
  std::vector<LanePolygon> lanes_;
  Eigen::AlignedBox2d extent_;
  double cell_ = 10.0;
  int cols_ = 0, rows_ = 0;
  std::vector<std::vector<uint32_t>> cells_;
};

}  // namespace covlm::spd
