// The canonical straight street (tests and benchmarks share it; STYLE.md: written once).
#include "sim/render_scenes.h"

#include <cmath>

#include "shared/rng.h"

namespace vabs::sim {
namespace {

Box MakeBox(float cx, float cy, float hl, float hw, float z0, float z1, float yaw, uint8_t cls,
            Material m, uint16_t colour) {
  Box b;
  b.cx_m = cx;
  b.cy_m = cy;
  b.half_length_m = hl;
  b.half_width_m = hw;
  b.z0_m = z0;
  b.z1_m = z1;
  b.yaw_rad = yaw;
  b.class_id = cls;
  b.material = m;
  b.colour = colour;
  return b;
}

}  // namespace

StaticScene MakeStraightStreet(int style_id, uint64_t seed) {
  StaticScene s;
  s.style_id = style_id;
  const float x0 = -100, x1 = 400;
  s.ground.Reset(x0 - 20, -40, x1 + 20, 40, 0.1f);
  const float road[8] = {x0, -4, x1, -4, x1, 4, x0, 4};
  const float walk_r[8] = {x0, -7, x1, -7, x1, -4, x0, -4};
  const float walk_l[8] = {x0, 4, x1, 4, x1, 7, x0, 7};
  s.ground.FillConvex(walk_r, 4, label::kSidewalk);
  s.ground.FillConvex(walk_l, 4, label::kSidewalk);
  s.ground.FillConvex(road, 4, label::kRoad);
  for (float x = x0 + 1.5f; x + 3 <= x1; x += 6) {
    const float dash[8] = {x, -0.075f, x + 3, -0.075f, x + 3, 0.075f, x, 0.075f};
    s.ground.FillConvex(dash, 4, label::kLaneMarking);
  }
  for (float y : {-3.725f, 3.725f}) {
    const float edge[8] = {x0, y - 0.075f, x1, y - 0.075f, x1, y + 0.075f, x0, y + 0.075f};
    s.ground.FillConvex(edge, 4, label::kLaneMarking);
  }
  s.ground.BakeTexture(style_id, seed);

  Rng rng(DeriveSeed(seed, HashName("straight_street")));
  for (int side = -1; side <= 1; side += 2) {
    float x = x0;
    while (x < x1) {
      const float lot = static_cast<float>(rng.Uniform(8, 20));
      const float cx = x + lot / 2;
      const double u = rng.Uniform();
      if (u < 0.65) {
        const float depth = static_cast<float>(rng.Uniform(6, 10));
        const float height = static_cast<float>(style_id == 0 ? rng.Uniform(5, 11) : rng.Uniform(8, 24));
        s.boxes.push_back(MakeBox(cx, side * (7.5f + depth / 2), lot / 2 - 0.05f, depth / 2, 0,
                                  height, 0, label::kBuilding, Material::kFacade,
                                  static_cast<uint16_t>(rng.Below(8))));
      } else if (u < 0.85) {
        s.boxes.push_back(MakeBox(cx, side * 7.55f, lot / 2, 0.05f, 0, 1.4f, 0, label::kFence,
                                  Material::kFence, static_cast<uint16_t>(rng.Below(3))));
        for (float k = 2; k < lot - 1; k += 5) {
          s.boxes.push_back(MakeBox(x + k, side * 10.0f, 0.25f, 0.25f, 0, 2.5f, 0,
                                    label::kVegetation, Material::kBark, 0));
          s.boxes.push_back(MakeBox(x + k, side * 10.0f, 1.8f, 1.8f, 2.0f, 5.0f, 0,
                                    label::kVegetation, Material::kFoliage,
                                    static_cast<uint16_t>(1 + rng.Below(3))));
        }
      } else {
        s.boxes.push_back(MakeBox(cx, side * 7.7f, lot / 2, 0.2f, 0, 2.2f, 0, label::kWall,
                                  Material::kBrick, static_cast<uint16_t>(rng.Below(3))));
      }
      x += lot;
    }
    for (float lx = x0 + 10; lx < x1; lx += 28) {
      s.boxes.push_back(MakeBox(lx, side * 4.5f, 0.1f, 0.1f, 0, 5.5f, 0, label::kPole,
                                Material::kMetal, 0));
    }
  }
  // A sign on the right sidewalk facing the ego, at x = 25 m.
  s.boxes.push_back(MakeBox(25, -4.4f, 0.05f, 0.05f, 0, 2.0f, 0, label::kPole, Material::kMetal, 1));
  s.boxes.push_back(MakeBox(25, -4.4f, 0.03f, 0.35f, 2.0f, 2.7f, 3.14159265f, label::kTrafficSign,
                            Material::kSignFace, 1));
  s.BuildGrid();
  return s;
}

int32_t AddCar(DynamicScene* scene, float x_m, float y_m, float yaw_rad, uint32_t instance_id,
               uint16_t colour) {
  const int32_t thing = scene->AddThing(label::kVehicle, instance_id);
  const float hl = 2.25f, hw = 0.95f, h = 1.5f;
  Box body = MakeBox(x_m, y_m, hl, hw, 0, 0.58f * h, yaw_rad, label::kVehicle,
                     Material::kCarPaint, colour);
  body.thing = thing;
  Box cabin = body;
  cabin.cx_m -= 0.12f * hl * std::cos(yaw_rad);
  cabin.cy_m -= 0.12f * hl * std::sin(yaw_rad);
  cabin.half_length_m = 0.58f * hl;
  cabin.half_width_m = 0.9f * hw;
  cabin.z0_m = body.z1_m;
  cabin.z1_m = h;
  cabin.material = Material::kCarCabin;
  scene->boxes.push_back(body);
  scene->boxes.push_back(cabin);
  return thing;
}

DynamicScene MakeStreetTraffic(int vehicles, int pedestrians, LightState light) {
  DynamicScene d;
  for (int k = 0; k < vehicles; ++k) {
    const bool own_lane = k % 2 == 0;
    AddCar(&d, 10.0f + 12.0f * k, own_lane ? -2.0f : 2.0f, own_lane ? 0.0f : 3.14159265f,
           1000 + k, static_cast<uint16_t>(k));
  }
  for (int k = 0; k < pedestrians; ++k) {
    Box b = MakeBox(8.0f + 7.0f * k, k % 2 ? 5.5f : -5.5f, 0.21f, 0.3f, 0, 1.8f, 1.5708f,
                    label::kPedestrian, Material::kClothes, static_cast<uint16_t>(k));
    b.thing = d.AddThing(label::kPedestrian, 2000 + k);
    d.boxes.push_back(b);
  }
  // The light: a pole on the right sidewalk and the head facing -x (towards the ego).
  AddLightHead(MakeBox(25, -5.0f, 0.2f, 0.2f, 2.7f, 3.7f, 3.14159265f, LightLabel(light),
                       Material::kLightHead, static_cast<uint16_t>(light)),
               3000, light, &d);
  d.boxes.push_back(MakeBox(25.25f, -5.0f, 0.12f, 0.12f, 0, 3.8f, 0, label::kPole,
                            Material::kMetal, 0));
  return d;
}

}  // namespace vabs::sim
