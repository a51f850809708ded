// The renderer's view of the world: a flat list of primitives (a top-down ground raster and
// oriented boxes standing on it), each with its semantic class, owner instance and material.
// The static part is built once per town; the dynamic part (actors, light states) per frame.
#pragma once

#include <cstdint>
#include <vector>

#include "sim/classes.h"

namespace vabs::sim {

struct Town;
class World;

// The 14 semantic classes of docs/design.md (sim/classes.h) as the uint8 ids of label images.
namespace label {
inline constexpr uint8_t Id(ClassId c) { return static_cast<uint8_t>(c); }
inline constexpr uint8_t kRoad = Id(ClassId::kRoad);
inline constexpr uint8_t kLaneMarking = Id(ClassId::kLaneMarking);
inline constexpr uint8_t kVehicle = Id(ClassId::kVehicle);
inline constexpr uint8_t kPedestrian = Id(ClassId::kPedestrian);
inline constexpr uint8_t kGreenLight = Id(ClassId::kGreenLight);
inline constexpr uint8_t kRedLight = Id(ClassId::kRedLight);
inline constexpr uint8_t kSidewalk = Id(ClassId::kSidewalk);
inline constexpr uint8_t kBuilding = Id(ClassId::kBuilding);
inline constexpr uint8_t kFence = Id(ClassId::kFence);
inline constexpr uint8_t kPole = Id(ClassId::kPole);
inline constexpr uint8_t kVegetation = Id(ClassId::kVegetation);
inline constexpr uint8_t kWall = Id(ClassId::kWall);
inline constexpr uint8_t kTrafficSign = Id(ClassId::kTrafficSign);
inline constexpr uint8_t kOther = Id(ClassId::kOther);  // sky and everything unnamed
inline constexpr int kNumClasses = ::vabs::sim::kNumClasses;
}  // namespace label

// How a surface looks (base colour and texture), independent of its class.
enum class Material : uint8_t {
  kAsphalt = 0,
  kLanePaint,
  kPavement,    // sidewalk tiles
  kGrass,       // unnamed ground
  kFacade,      // building walls with windows
  kRoof,
  kBrick,       // walls
  kFence,
  kMetal,       // poles, sign posts
  kFoliage,
  kBark,
  kCarPaint,
  kCarCabin,    // windows all round, painted roof
  kClothes,
  kLightHead,   // traffic-light housing with the lit lamp
  kSignFace,
  kCount
};

enum class LightState : uint8_t { kNone = 0, kGreen, kYellow, kRed };

// Top-down raster of the ground plane z = 0. Each cell holds a label id (road, lane marking,
// sidewalk or other) in its low 4 bits and a texture shade 0..15 in its high 4 bits, so the
// renderer gets both from one lookup. Cell (i, j) covers x in [x0 + i*cell, x0 + (i+1)*cell),
// same for y.
struct GroundRaster {
  float x0_m = 0, y0_m = 0;
  float cell_m = 0.1f;
  int nx = 0, ny = 0;
  std::vector<uint8_t> cells;  // [ny][nx], row-major in y: label | shade << 4

  size_t Index(int i, int j) const { return static_cast<size_t>(j) * nx + i; }

  // The label at world (x, y); kOther outside the raster.
  uint8_t At(float x_m, float y_m) const { return CellAt(x_m, y_m) & 0x0F; }
  // The whole cell (label | shade << 4) at world (x, y); kOther with shade 0 outside.
  uint8_t CellAt(float x_m, float y_m) const {
    const float gx = (x_m - x0_m) / cell_m, gy = (y_m - y0_m) / cell_m;
    if (!(gx >= 0 && gy >= 0 && gx < nx && gy < ny)) return label::kOther;
    return cells[Index(static_cast<int>(gx), static_cast<int>(gy))];
  }
  // Allocates an nx × ny raster covering [x0, x1) × [y0, y1), filled with kOther.
  void Reset(float x0, float y0, float x1, float y1, float cell);
  // Paints every cell whose centre lies in the convex polygon (counter-clockwise or clockwise).
  void FillConvex(const float* xy, int n, uint8_t label_id);
  // Paints every cell whose centre is within `half_width_m` of the segment a-b.
  void FillSegment(float ax, float ay, float bx, float by, float half_width_m, uint8_t label_id);
  // Writes the texture shades of all cells from their labels (asphalt grain and patches,
  // paving tiles, grass), after painting. Deterministic in (style_id, seed).
  void BakeTexture(int style_id, uint64_t seed);
};

// An oriented box standing upright: footprint centred at (cx, cy), rotated by yaw, spanning
// heights [z0, z1]. Poles, cylinders and trunks are thin boxes.
struct Box {
  float cx_m = 0, cy_m = 0;
  float z0_m = 0, z1_m = 1;
  float half_length_m = 0.5f, half_width_m = 0.5f;  // along yaw / across
  float yaw_rad = 0;
  uint8_t class_id = label::kOther;
  Material material = Material::kFacade;
  uint16_t colour = 0;  // palette index / variation seed of the material
  int32_t thing = -1;   // index into the frame's things (vehicle, pedestrian, light head); -1 none
};

// A countable object the renderer reports 2D boxes for.
struct Thing {
  uint8_t class_id = label::kVehicle;
  uint32_t instance_id = 0;  // the world's id of the actor or light
  LightState light = LightState::kNone;
};

// A uniform 2D grid over the static boxes, for culling: cell (i, j) lists the boxes whose
// footprint's bounding circle overlaps it.
struct BoxGrid {
  float x0_m = 0, y0_m = 0, cell_m = 16;
  int nx = 0, ny = 0;
  std::vector<uint32_t> cell_start;  // [ny*nx + 1] offsets into `items`
  std::vector<uint32_t> items;
};

// The part of the scene that never moves: built once per town. Its boxes have thing = -1.
struct StaticScene {
  int style_id = 0;  // town look: building palettes and facade patterns (Town01 0, Town02 1)
  GroundRaster ground;
  std::vector<Box> boxes;
  BoxGrid grid;
  // Traffic-light heads: drawn with the dynamic scene, since their class follows their state.
  struct LightHeadBox {
    Box box;
    int head = -1;              // index into the world's lights
    uint32_t instance_id = 0;
  };
  std::vector<LightHeadBox> light_heads;
  // (Re)builds `grid` from `boxes`; call after changing boxes.
  void BuildGrid(float cell_m = 16.0f);
};

// What moves or changes per frame: actors and traffic-light heads.
struct DynamicScene {
  std::vector<Box> boxes;
  std::vector<Thing> things;
  void Clear() {
    boxes.clear();
    things.clear();
  }
  // Appends a thing and returns its index, for Box::thing.
  int32_t AddThing(uint8_t class_id, uint32_t instance_id, LightState light = LightState::kNone) {
    things.push_back({class_id, instance_id, light});
    return static_cast<int32_t>(things.size()) - 1;
  }
};

// The label of a traffic-light head in `state`: green → green light; yellow and red → red light.
inline uint8_t LightLabel(LightState state) {
  return state == LightState::kGreen ? label::kGreenLight : label::kRedLight;
}

// Appends a traffic-light head (`head`: the lamp box, +length facing the traffic it governs):
// the lamp face, labelled with the state and boxed as the light's thing, and the housing
// behind it, labelled as pole (seen from the side or the back a head shows no lamps).
void AddLightHead(const Box& head, uint32_t instance_id, LightState state, DynamicScene* out);

// The world adapters. BuildStaticScene paints the town's ground quads into a raster of
// `cell_m` cells and turns its static objects into boxes (cylinders become square boxes);
// light heads go to StaticScene::light_heads. Deterministic; the result is immutable per town.
StaticScene BuildStaticScene(const Town& town, float cell_m = 0.1f);
// Fills `out` (cleared first) with the world's vehicles (body and cabin boxes), pedestrians and
// light heads in their current state. The ego is not drawn: the cameras sit on it.
void BuildDynamicScene(const World& world, const StaticScene& scene, DynamicScene* out);

}  // namespace vabs::sim
