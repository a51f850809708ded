// Scene primitives: painting the ground raster and indexing static boxes for culling.
#include "sim/scene.h"

#include <algorithm>
#include <cmath>

#include "shared/rng.h"
#include "shared/status.h"
#include "sim/town.h"
#include "sim/world.h"

namespace vabs::sim {

void GroundRaster::Reset(float x0, float y0, float x1, float y1, float cell) {
  VABS_CHECK(cell > 0 && x1 > x0 && y1 > y0);
  x0_m = x0;
  y0_m = y0;
  cell_m = cell;
  nx = static_cast<int>(std::ceil((x1 - x0) / cell));
  ny = static_cast<int>(std::ceil((y1 - y0) / cell));
  cells.assign(static_cast<size_t>(nx) * ny, label::kOther);
}

void GroundRaster::FillConvex(const float* xy, int n, uint8_t label_id) {
  float minx = xy[0], maxx = xy[0], miny = xy[1], maxy = xy[1];
  for (int k = 1; k < n; ++k) {
    minx = std::min(minx, xy[2 * k]);
    maxx = std::max(maxx, xy[2 * k]);
    miny = std::min(miny, xy[2 * k + 1]);
    maxy = std::max(maxy, xy[2 * k + 1]);
  }
  // Orientation-independent inside test: all edge cross products share a sign.
  const int i0 = std::max(0, static_cast<int>(std::floor((minx - x0_m) / cell_m)));
  const int i1 = std::min(nx - 1, static_cast<int>(std::floor((maxx - x0_m) / cell_m)));
  const int j0 = std::max(0, static_cast<int>(std::floor((miny - y0_m) / cell_m)));
  const int j1 = std::min(ny - 1, static_cast<int>(std::floor((maxy - y0_m) / cell_m)));
  for (int j = j0; j <= j1; ++j) {
    const float py = y0_m + (j + 0.5f) * cell_m;
    for (int i = i0; i <= i1; ++i) {
      const float px = x0_m + (i + 0.5f) * cell_m;
      bool pos = false, neg = false;
      for (int k = 0; k < n; ++k) {
        const int l = (k + 1) % n;
        const float c = (xy[2 * l] - xy[2 * k]) * (py - xy[2 * k + 1]) -
                        (xy[2 * l + 1] - xy[2 * k + 1]) * (px - xy[2 * k]);
        pos |= c > 0;
        neg |= c < 0;
      }
      if (!(pos && neg)) cells[Index(i, j)] = label_id;
    }
  }
}

void GroundRaster::FillSegment(float ax, float ay, float bx, float by, float half_width_m,
                               uint8_t label_id) {
  const float minx = std::min(ax, bx) - half_width_m, maxx = std::max(ax, bx) + half_width_m;
  const float miny = std::min(ay, by) - half_width_m, maxy = std::max(ay, by) + half_width_m;
  const int i0 = std::max(0, static_cast<int>(std::floor((minx - x0_m) / cell_m)));
  const int i1 = std::min(nx - 1, static_cast<int>(std::floor((maxx - x0_m) / cell_m)));
  const int j0 = std::max(0, static_cast<int>(std::floor((miny - y0_m) / cell_m)));
  const int j1 = std::min(ny - 1, static_cast<int>(std::floor((maxy - y0_m) / cell_m)));
  const float dx = bx - ax, dy = by - ay;
  const float len2 = std::max(dx * dx + dy * dy, 1e-12f);
  const float r2 = half_width_m * half_width_m;
  for (int j = j0; j <= j1; ++j) {
    const float py = y0_m + (j + 0.5f) * cell_m;
    for (int i = i0; i <= i1; ++i) {
      const float px = x0_m + (i + 0.5f) * cell_m;
      const float t = std::clamp(((px - ax) * dx + (py - ay) * dy) / len2, 0.0f, 1.0f);
      const float ex = ax + t * dx - px, ey = ay + t * dy - py;
      if (ex * ex + ey * ey <= r2) cells[Index(i, j)] = label_id;
    }
  }
}

namespace {

// Smooth noise over the raster: random values on a lattice of `period` metres, bilinearly
// interpolated. Coordinates are relative to the raster's origin, so never negative.
class Lattice {
 public:
  Lattice(uint64_t seed, float period_m, float extent_x_m, float extent_y_m)
      : inv_period_(1.0f / period_m),
        nx_(static_cast<int>(extent_x_m / period_m) + 2),
        ny_(static_cast<int>(extent_y_m / period_m) + 2),
        v_(static_cast<size_t>(nx_) * ny_) {
    for (size_t k = 0; k < v_.size(); ++k) {
      v_[k] = static_cast<float>(SplitMix64(seed + k) >> 40) * (1.0f / 16777216.0f);
    }
  }
  float At(float x, float y) const {
    const float fx = x * inv_period_, fy = y * inv_period_;
    const int i = std::min(static_cast<int>(fx), nx_ - 2), j = std::min(static_cast<int>(fy), ny_ - 2);
    const float tx = fx - i, ty = fy - j;
    const float* r0 = &v_[static_cast<size_t>(j) * nx_ + i];
    const float* r1 = r0 + nx_;
    return (r0[0] * (1 - tx) + r0[1] * tx) * (1 - ty) + (r1[0] * (1 - tx) + r1[1] * tx) * ty;
  }

 private:
  float inv_period_;
  int nx_, ny_;
  std::vector<float> v_;
};

}  // namespace

void GroundRaster::BakeTexture(int style_id, uint64_t seed) {
  const uint64_t base = DeriveSeed(seed, HashName("ground_texture") + style_id);
  const float ex = nx * cell_m, ey = ny * cell_m;
  const Lattice patches(DeriveSeed(base, 1), 3.0f, ex, ey);
  const Lattice fine(DeriveSeed(base, 2), 0.7f, ex, ey);
  const Lattice repairs(DeriveSeed(base, 3), 9.0f, ex, ey);
  const Lattice wear(DeriveSeed(base, 4), 1.5f, ex, ey);
  const Lattice meadow(DeriveSeed(base, 5), 4.0f, ex, ey);
  const float tile = style_id % 2 == 0 ? 0.6f : 0.4f;  // Town02: smaller pavers
  for (int j = 0; j < ny; ++j) {
    const float y = (j + 0.5f) * cell_m;  // relative to the origin, as the lattices are
    for (int i = 0; i < nx; ++i) {
      const float x = (i + 0.5f) * cell_m;
      uint8_t& cell = cells[Index(i, j)];
      const uint8_t l = cell & 0x0F;
      const float grain = static_cast<float>(SplitMix64(base + static_cast<uint64_t>(j) * nx + i) >> 40) *
                          (1.0f / 16777216.0f);
      float v;  // shade in [0, 1]
      if (l == label::kRoad) {
        v = 0.55f * patches.At(x, y) + 0.25f * grain + 0.2f * fine.At(x, y);
        if (repairs.At(x, y) > 0.8f) v *= 0.55f;  // tar repairs
      } else if (l == label::kSidewalk) {
        // Paving tiles in world coordinates, so that they line up across the town.
        const float tu = (x0_m + x) / tile, tv = (y0_m + y) / tile;
        const float fu = tu - std::floor(tu), fv = tv - std::floor(tv);
        const bool grout = fu < cell_m / tile || fv < cell_m / tile;
        const uint64_t stone_id = static_cast<uint64_t>(static_cast<int64_t>(std::floor(tu)) * 131071 +
                                                        static_cast<int64_t>(std::floor(tv)));
        const float stone = static_cast<float>(SplitMix64(base ^ SplitMix64(stone_id)) >> 40) *
                            (1.0f / 16777216.0f);
        v = grout ? 0.05f : 0.45f + 0.35f * stone + 0.2f * grain;
      } else if (l == label::kLaneMarking) {
        v = 0.6f + 0.4f * grain * wear.At(x, y);
      } else {
        v = 0.5f * meadow.At(x, y) + 0.5f * grain;
      }
      const int shade = std::clamp(static_cast<int>(v * 16.0f), 0, 15);
      cell = static_cast<uint8_t>(l | (shade << 4));
    }
  }
}

void StaticScene::BuildGrid(float cell_m) {
  grid = BoxGrid{};
  grid.cell_m = cell_m;
  if (boxes.empty()) {
    grid.cell_start.assign(1, 0);
    return;
  }
  float minx = 1e30f, miny = 1e30f, maxx = -1e30f, maxy = -1e30f;
  for (const Box& b : boxes) {
    VABS_CHECK(b.thing < 0);  // static boxes belong to no thing: things live in DynamicScene
    const float r = std::hypot(b.half_length_m, b.half_width_m);
    minx = std::min(minx, b.cx_m - r);
    miny = std::min(miny, b.cy_m - r);
    maxx = std::max(maxx, b.cx_m + r);
    maxy = std::max(maxy, b.cy_m + r);
  }
  grid.x0_m = minx;
  grid.y0_m = miny;
  grid.nx = std::max(1, static_cast<int>(std::ceil((maxx - minx) / cell_m)));
  grid.ny = std::max(1, static_cast<int>(std::ceil((maxy - miny) / cell_m)));
  const size_t ncells = static_cast<size_t>(grid.nx) * grid.ny;
  // Two passes (count, then fill) give a compact CSR layout.
  std::vector<uint32_t> count(ncells + 1, 0);
  auto for_cells = [&](const Box& b, auto&& fn) {
    const float r = std::hypot(b.half_length_m, b.half_width_m);
    const int i0 = std::clamp(static_cast<int>((b.cx_m - r - grid.x0_m) / cell_m), 0, grid.nx - 1);
    const int i1 = std::clamp(static_cast<int>((b.cx_m + r - grid.x0_m) / cell_m), 0, grid.nx - 1);
    const int j0 = std::clamp(static_cast<int>((b.cy_m - r - grid.y0_m) / cell_m), 0, grid.ny - 1);
    const int j1 = std::clamp(static_cast<int>((b.cy_m + r - grid.y0_m) / cell_m), 0, grid.ny - 1);
    for (int j = j0; j <= j1; ++j)
      for (int i = i0; i <= i1; ++i) fn(static_cast<size_t>(j) * grid.nx + i);
  };
  for (const Box& b : boxes) for_cells(b, [&](size_t c) { ++count[c + 1]; });
  for (size_t c = 0; c < ncells; ++c) count[c + 1] += count[c];
  grid.cell_start = count;
  grid.items.resize(count[ncells]);
  std::vector<uint32_t> fill(count.begin(), count.end() - 1);
  for (uint32_t k = 0; k < boxes.size(); ++k) {
    for_cells(boxes[k], [&](size_t c) { grid.items[fill[c]++] = k; });
  }
}

namespace {

Material MaterialOf(const StaticObject& o) {
  switch (o.class_id) {
    case ClassId::kBuilding: return Material::kFacade;
    case ClassId::kFence: return Material::kFence;
    case ClassId::kWall: return Material::kBrick;
    case ClassId::kPole: return Material::kMetal;
    case ClassId::kTrafficSign: return Material::kSignFace;
    case ClassId::kVegetation:
      // Trunks are thin cylinders standing on the ground; crowns and hedges are foliage.
      return o.z_min_m <= 0 && o.box.half_width_m < 0.4 && o.height_m > 1.5 ? Material::kBark
                                                                             : Material::kFoliage;
    default: return Material::kMetal;
  }
}

Box BoxOf(const StaticObject& o) {
  Box b;
  b.cx_m = static_cast<float>(o.box.center.x);
  b.cy_m = static_cast<float>(o.box.center.y);
  b.z0_m = static_cast<float>(o.z_min_m);
  b.z1_m = static_cast<float>(o.z_min_m + o.height_m);
  b.yaw_rad = static_cast<float>(o.box.yaw_rad);
  b.half_width_m = static_cast<float>(o.box.half_width_m);
  // A cylinder of radius half_width becomes the square box around it.
  b.half_length_m = static_cast<float>(o.shape == Shape::kCylinder ? o.box.half_width_m
                                                                   : o.box.half_length_m);
  b.class_id = label::Id(o.class_id);
  b.material = MaterialOf(o);
  b.colour = o.style_id;
  return b;
}

LightState SceneLight(TrafficLightState s) {
  switch (s) {
    case TrafficLightState::kGreen: return LightState::kGreen;
    case TrafficLightState::kYellow: return LightState::kYellow;
    default: return LightState::kRed;
  }
}

}  // namespace

StaticScene BuildStaticScene(const Town& town, float cell_m) {
  StaticScene scene;
  scene.style_id = town.style;
  const float margin = 20.0f;
  scene.ground.Reset(static_cast<float>(town.min_corner.x) - margin,
                     static_cast<float>(town.min_corner.y) - margin,
                     static_cast<float>(town.max_corner.x) + margin,
                     static_cast<float>(town.max_corner.y) + margin, cell_m);
  // Paint by priority: sidewalks, then roads over them, then markings on top.
  for (ClassId cls : {ClassId::kSidewalk, ClassId::kRoad, ClassId::kLaneMarking}) {
    for (const GroundQuad& q : town.ground) {
      if (q.class_id != cls) continue;
      float xy[8];
      for (int k = 0; k < 4; ++k) {
        xy[2 * k] = static_cast<float>(q.corners[k].x);
        xy[2 * k + 1] = static_cast<float>(q.corners[k].y);
      }
      scene.ground.FillConvex(xy, 4, label::Id(cls));
    }
  }
  for (const StaticObject& o : town.objects) {
    if (o.light_head >= 0) {
      Box b = BoxOf(o);
      b.material = Material::kLightHead;
      scene.light_heads.push_back({b, o.light_head, o.instance_id});
      continue;
    }
    scene.boxes.push_back(BoxOf(o));
  }
  scene.ground.BakeTexture(town.style, HashName(town.name));
  scene.BuildGrid();
  return scene;
}

void BuildDynamicScene(const World& world, const StaticScene& scene, DynamicScene* out) {
  out->Clear();
  for (const Vehicle& v : world.vehicles()) {
    const int32_t thing = out->AddThing(label::kVehicle, v.instance_id);
    const float hl = static_cast<float>(v.length_m / 2), hw = static_cast<float>(v.width_m / 2);
    const float h = static_cast<float>(v.height_m);
    const float c = static_cast<float>(std::cos(v.pose.yaw_rad));
    const float s = static_cast<float>(std::sin(v.pose.yaw_rad));
    Box body;
    body.cx_m = static_cast<float>(v.pose.position.x);
    body.cy_m = static_cast<float>(v.pose.position.y);
    body.yaw_rad = static_cast<float>(v.pose.yaw_rad);
    body.half_length_m = hl;
    body.half_width_m = hw;
    body.z0_m = 0;
    body.z1_m = 0.58f * h;
    body.class_id = label::kVehicle;
    body.material = Material::kCarPaint;
    body.colour = v.style_id;
    body.thing = thing;
    Box cabin = body;
    cabin.cx_m -= 0.12f * hl * c;  // the cabin sits a little behind the centre
    cabin.cy_m -= 0.12f * hl * s;
    cabin.half_length_m = 0.58f * hl;
    cabin.half_width_m = 0.9f * hw;
    cabin.z0_m = body.z1_m;
    cabin.z1_m = h;
    cabin.material = Material::kCarCabin;
    out->boxes.push_back(body);
    out->boxes.push_back(cabin);
  }
  for (const Pedestrian& p : world.pedestrians()) {
    Box b;
    b.cx_m = static_cast<float>(p.pose.position.x);
    b.cy_m = static_cast<float>(p.pose.position.y);
    b.yaw_rad = static_cast<float>(p.pose.yaw_rad);
    b.half_length_m = static_cast<float>(0.7 * p.radius_m);
    b.half_width_m = static_cast<float>(p.radius_m);
    b.z0_m = 0;
    b.z1_m = static_cast<float>(p.height_m);
    b.class_id = label::kPedestrian;
    b.material = Material::kClothes;
    b.colour = p.style_id;
    b.thing = out->AddThing(label::kPedestrian, p.instance_id);
    out->boxes.push_back(b);
  }
  for (const StaticScene::LightHeadBox& l : scene.light_heads)
    AddLightHead(l.box, l.instance_id, SceneLight(world.light_state(l.head)), out);
}

void AddLightHead(const Box& head, uint32_t instance_id, LightState state, DynamicScene* out) {
  constexpr float kFaceM = 0.03f;  // thickness of the lamp face
  const float c = std::cos(head.yaw_rad), s = std::sin(head.yaw_rad);
  const float shift = head.half_length_m - 0.5f * kFaceM;
  Box face = head;
  face.cx_m += c * shift;
  face.cy_m += s * shift;
  face.half_length_m = 0.5f * kFaceM;
  face.class_id = LightLabel(state);
  face.material = Material::kLightHead;
  face.colour = static_cast<uint16_t>(state);
  face.thing = out->AddThing(face.class_id, instance_id, state);
  Box housing = head;
  housing.cx_m -= c * 0.5f * kFaceM;
  housing.cy_m -= s * 0.5f * kFaceM;
  housing.half_length_m = head.half_length_m - 0.5f * kFaceM;
  housing.class_id = label::kPole;
  housing.material = Material::kLightHead;
  housing.colour = static_cast<uint16_t>(state);
  housing.thing = -1;
  out->boxes.push_back(face);
  out->boxes.push_back(housing);
}

}  // namespace vabs::sim
