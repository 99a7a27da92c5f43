// Object categories in released files (rules-v2 "Object categories in released files"): the
// public CoVLM-Bench loader's vocabulary in `category`, the SPD class kept in `category_raw`.
// The public encoder turns any word outside its list into `unknown` without a warning, so every
// file, prompt, review sheet and statistic uses these words and no other; this is the one place
// that maps an SPD class to one.
#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <string_view>

#include "builder/spd/types.h"

namespace covlm {

// In the public loader's order (../shared/spec/covlm-bench-formats.md, "Vocabularies").
enum class Category : uint8_t {
  Car, Truck, Bus, Van, Pedestrian, Cyclist, Bicycle, Motorcycle, TrafficCone, Barrier, Object, Unknown
};
inline constexpr int kNumCategories = 12;

std::string_view category_name(Category c);  // "car", ..., "traffic_cone", ..., "unknown"
const std::array<std::string_view, kNumCategories>& public_category_names();
std::optional<Category> parse_category(std::string_view name);  // exact public word

// Car car, Truck truck, Van van, Bus bus, Pedestrian pedestrian, Cyclist cyclist, Tricyclist
// cyclist, Motorcyclist motorcycle, Barrowlist object, Trafficcone traffic_cone.
Category public_category(spd::ObjectClass c);
// The SPD class as a label file writes it, case-insensitively; anything else is unknown.
Category public_category(std::string_view spd_class);

}  // namespace covlm
