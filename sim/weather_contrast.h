// How each weather looks to a camera, measured on rendered frames: the road's brightness and
// how far the lane marking and the sidewalk stand out from it. `vabs sim weathers` prints it;
// the weather test holds every weather to a floor of ClearNoon's lane contrast.
#pragma once

#include <string>
#include <vector>

#include "shared/status.h"
#include "sim/camera.h"
#include "sim/scene.h"

namespace vabs::sim {

// Mean luma (BT.601, 0..255) per class over the frames of one weather, and the mean colour.
struct WeatherLook {
  int weather = 0;
  std::string name;
  double sun_elevation_deg = 0;
  double road_luma = 0;
  double lane_minus_road = 0;                 // lane-marking luma − road luma
  double sidewalk_minus_road = 0;             // sidewalk luma − road luma
  double mean_r = 0, mean_g = 0, mean_b = 0;  // the whole image, 0..255
  int frames = 0;
};

// A fixed set of ego poses on a town's NoCrash routes (the expert drives each of the first
// `routes` routes in an empty world; a pose every `every_steps` steps after the start, up to
// `per_route` of them).
struct WeatherProbe {
  std::string town = "Town02";
  int routes = 8;
  int per_route = 3;
  int every_steps = 40;
  int width = 100, height = 44;
};

// The poses of `probe` (deterministic: the same every call).
Result<std::vector<Pose2D>> ProbePoses(const WeatherProbe& probe);

// The look of every weather id in `weathers` over the probe's frames (front camera, empty
// world, the same poses and steps in every weather).
Result<std::vector<WeatherLook>> MeasureWeathers(const WeatherProbe& probe,
                                                 const std::vector<int>& weathers);

}  // namespace vabs::sim
