// The 14 semantic classes of the simulator (docs/design.md), shared by the world's geometry, the
// renderer's label image and the abstraction class sets.
#pragma once

#include <cstdint>
#include <optional>
#include <string_view>

namespace vabs::sim {

// Class ids in docs/design.md order, so that the class sets are prefixes: SIX = ids 0..5,
// SEVEN = ids 0..6 (adds sidewalk), FOURTEEN = all. FIVE = SIX with kLaneMarking relabelled
// kRoad. Yellow lights are labelled kRedLight. kOther is the sky and everything else.
enum class ClassId : uint8_t {
  kRoad = 0,
  kLaneMarking = 1,
  kVehicle = 2,
  kPedestrian = 3,
  kGreenLight = 4,
  kRedLight = 5,
  kSidewalk = 6,
  kBuilding = 7,
  kFence = 8,
  kPole = 9,
  kVegetation = 10,
  kWall = 11,
  kTrafficSign = 12,
  kOther = 13,
};

inline constexpr int kNumClasses = 14;

// "road", "lane_marking", ... (snake_case, stable: used in metric names).
std::string_view ClassName(ClassId id);
// The inverse of ClassName; nullopt for an unknown name.
std::optional<ClassId> ClassFromName(std::string_view name);

}  // namespace vabs::sim
