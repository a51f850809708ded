// Canonical synthetic scenes for the renderer's tests and benchmarks: a straight street whose
// geometry is known exactly, so tests can say where the road, a car or a light must appear.
#pragma once

#include <cstdint>

#include "sim/scene.h"

namespace vabs::sim {

// A straight two-lane street along +x from x = -100 to x = 400 m: road |y| < 4 m (lanes keep
// right: the ego's lane is y in [-4, 0]), dashed centre line (3 m on / 3 m off, 0.15 m wide),
// edge lines, sidewalks 4 < |y| < 7, then a row of buildings (|y| from 7.5 to 17.5) with gaps
// holding trees, fences and walls; street lamps and a sign on the sidewalks. `style_id` picks
// the town look (0 Town01, 1 Town02); `seed` the building sizes and colours.
StaticScene MakeStraightStreet(int style_id, uint64_t seed);

// Traffic for MakeStraightStreet: `vehicles` cars (alternating lanes, from 10 m ahead, 12 m
// apart), `pedestrians` on the sidewalks, and one traffic-light head at x = 40 m on the right
// facing the ego, in state `light`. Instance ids: vehicles 1000+k, pedestrians 2000+k, the
// light 3000.
DynamicScene MakeStreetTraffic(int vehicles, int pedestrians, LightState light);

// Adds a car (body and cabin boxes, one thing) at (x, y) with yaw; returns its thing index.
int32_t AddCar(DynamicScene* scene, float x_m, float y_m, float yaw_rad, uint32_t instance_id,
               uint16_t colour);

}  // namespace vabs::sim
