#include "builder/spd/types.h"

#include "builder/spd/validate.h"

#include <algorithm>
#include <cctype>

namespace covlm::spd {
namespace {
constexpr std::array<std::string_view, kNumClasses> kClassNames = {
    "Car", "Truck", "Van", "Bus", "Pedestrian", "Cyclist", "Tricyclist", "Motorcyclist",
    "Barrowlist", "TrafficCone"};

bool iequals(std::string_view a, std::string_view b) {
  return a.size() == b.size() && std::equal(a.begin(), a.end(), b.begin(), [](char x, char y) {
           return std::tolower(static_cast<unsigned char>(x)) ==
                  std::tolower(static_cast<unsigned char>(y));
         });
}
}  // namespace

std::string_view class_name(ObjectClass c) { return kClassNames[static_cast<size_t>(c)]; }

std::optional<ObjectClass> parse_class(std::string_view s) {
  for (size_t i = 0; i < kClassNames.size(); ++i)
    if (iequals(s, kClassNames[i])) return static_cast<ObjectClass>(i);
  return std::nullopt;
}

std::string_view from_side_name(FromSide s) {
  switch (s) {
    case FromSide::Veh: return "veh";
    case FromSide::Inf: return "inf";
    case FromSide::Coop: return "coop";
  }
  return "veh";
}

std::optional<FromSide> parse_from_side(std::string_view s) {
  if (s == "veh") return FromSide::Veh;
  if (s == "inf") return FromSide::Inf;
  if (s == "coop") return FromSide::Coop;
  return std::nullopt;
}

std::string to_string(const Problem& p) {
  // Every part may quote the tree's own bytes: escaped, so one problem is always one line.
  std::string out = escape_control(p.file);
  if (!p.field.empty()) out += ": field '" + escape_control(p.field) + "'";
  out += ": " + escape_control(p.message);
  return out;
}

const VehicleFrame* Dataset::find_vehicle(const std::string& id) const {
  auto it = vehicle_index.find(id);
  return it == vehicle_index.end() ? nullptr : &vehicle[it->second];
}
const InfraFrame* Dataset::find_infra(const std::string& id) const {
  auto it = infra_index.find(id);
  return it == infra_index.end() ? nullptr : &infra[it->second];
}
const CoopPair* Dataset::find_coop(const std::string& vehicle_frame) const {
  auto it = coop_index.find(vehicle_frame);
  return it == coop_index.end() ? nullptr : &coop[it->second];
}

}  // namespace covlm::spd
