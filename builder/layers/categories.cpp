#include "builder/layers/categories.h"

#include <string>

namespace covlm {
namespace {

constexpr std::array<std::string_view, kNumCategories> kNames = {
    "car", "truck", "bus", "van", "pedestrian", "cyclist", "bicycle", "motorcycle", "traffic_cone", "barrier",
    "object", "unknown"};

// Indexed by spd::ObjectClass (its README order).
constexpr std::array<Category, spd::kNumClasses> kFromSpd = {
    Category::Car,         // Car
    Category::Truck,       // Truck
    Category::Van,         // Van
    Category::Bus,         // Bus
    Category::Pedestrian,  // Pedestrian
    Category::Cyclist,     // Cyclist
    Category::Cyclist,     // Tricyclist: a rider on a pedal tricycle, as the loader's cyclist
    Category::Motorcycle,  // Motorcyclist
    Category::Object,      // Barrowlist: a hand cart, no loader class of its own
    Category::TrafficCone  // TrafficCone
};

}  // namespace

std::string_view category_name(Category c) { return kNames[static_cast<size_t>(c)]; }

const std::array<std::string_view, kNumCategories>& public_category_names() { return kNames; }

std::optional<Category> parse_category(std::string_view name) {
  for (size_t i = 0; i < kNames.size(); ++i)
    if (kNames[i] == name) return static_cast<Category>(i);
  return std::nullopt;
}

Category public_category(spd::ObjectClass c) { return kFromSpd[static_cast<size_t>(c)]; }

Category public_category(std::string_view spd_class) {
  const auto c = spd::parse_class(spd_class);
  return c ? public_category(*c) : Category::Unknown;
}

}  // namespace covlm
