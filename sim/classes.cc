// Names of the semantic classes.
#include "sim/classes.h"

#include <array>

namespace vabs::sim {
namespace {
constexpr std::array<std::string_view, kNumClasses> kNames = {
    "road",   "lane_marking", "vehicle", "pedestrian", "green_light", "red_light", "sidewalk",
    "building", "fence",      "pole",    "vegetation", "wall",        "traffic_sign", "other"};
}  // namespace

std::string_view ClassName(ClassId id) {
  const int i = static_cast<int>(id);
  return i >= 0 && i < kNumClasses ? kNames[i] : "unknown";
}

std::optional<ClassId> ClassFromName(std::string_view name) {
  for (int i = 0; i < kNumClasses; ++i)
    if (kNames[i] == name) return static_cast<ClassId>(i);
  return std::nullopt;
}

}  // namespace vabs::sim
