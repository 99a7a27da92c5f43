// What the reader accepts beyond "the right JSON type": the shape of every id that later becomes
// part of a file name or a database key, and the sane range of every number
// (docs/spd-reader.md, "Ids and ranges"). One table, so the documentation and the checks agree.
#pragma once

#include <string>
#include <string_view>

namespace covlm::spd {

// Each returns why `s` is not acceptable, or "" when it is. The reasons quote the value
// (escaped, so a control byte or a 30-digit string reads clearly).
std::string frame_id_problem(std::string_view s);     // exactly 6 ASCII digits ("000009")
std::string sequence_id_problem(std::string_view s);  // exactly 4 ASCII digits ("0000")
// 1 to 18 ASCII digits, or "-1" where the format uses it for "that side did not see it".
std::string track_id_problem(std::string_view s, bool minus_one_allowed);
// A label token: 1 to 128 characters of [A-Za-z0-9._-] (UUIDs, "-1").
std::string token_problem(std::string_view s);

// `s` with every control byte (below 0x20, and 0x7f) written as an escape (\x0a), so text taken from a tree (a path, an id) cannot start a new line or move the
// cursor on a terminal: a crafted path must not forge a "0 problems" line. Other bytes stay.
std::string escape_control(std::string_view s);

// The closed range [lo, hi] a number must lie in, with the unit used in messages.
struct Range {
  double lo, hi;
  const char* unit;
};

namespace ranges {
inline constexpr Range kLabelLocation{-1e4, 1e4, "m"};      // 3d_location, in a LiDAR frame
inline constexpr Range kLabelDimension{0, 100, "m"};        // 3d_dimensions h, w, l
inline constexpr Range kAngle{-6.2832, 6.2832, "rad"};      // rotation, alpha (about [-pi, pi])
inline constexpr Range kPixel{-1e5, 1e5, "px"};             // a side label's 2d_box
inline constexpr Range kAnyFinite{-1.7e308, 1.7e308, ""};  // a cooperative 2d_box: not an image box
inline constexpr Range kState{0, 3, ""};                    // truncated_state, occluded_state
inline constexpr Range kSensorTranslation{-1e3, 1e3, "m"};  // lidar/virtual lidar to camera, to novatel
inline constexpr Range kWorldTranslation{-1e8, 1e8, "m"};   // novatel_to_world, virtuallidar_to_world
inline constexpr Range kProjectionEntry{-1e3, 1e3, ""};  // virtuallidar_to_camera's 3x3
inline constexpr Range kIntrinsic{-1e6, 1e6, "px"};         // cam_K / P entries
inline constexpr Range kDistortion{-1e3, 1e3, ""};          // cam_D
inline constexpr Range kOffset{-100, 100, "m"};             // system_error_offset
// Microseconds since the epoch: after 0, before the year 5138.
inline constexpr double kTimestampMax = 1e17;
inline constexpr int kNumFramesMax = 1000000;
}  // namespace ranges

// "" when lo <= v <= hi (and v is finite); else "expected ... in [lo, hi] unit, found v".
std::string range_problem(double v, const Range& r);

}  // namespace covlm::spd
