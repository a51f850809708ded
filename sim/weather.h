// The 15 weathers of CARLA 0.8.4 (ids and names as CARLA's) as the renderer's lighting,
// sky, wetness, rain, fog and sensor-noise parameters. Weather changes RGB only, never labels.
#pragma once

#include <array>
#include <string>
#include <string_view>

#include "shared/status.h"

namespace vabs::sim {

inline constexpr int kNumWeathers = 15;
// NoCrash splits (docs/design.md).
inline constexpr std::array<int, 4> kTrainWeathers = {1, 3, 6, 8};
inline constexpr std::array<int, 2> kTestWeathers = {10, 14};

struct Rgb3 {
  float r = 0, g = 0, b = 0;
};

// Everything the renderer needs to know about one weather. Colours are linear 0..1.
struct WeatherParams {
  int id = 0;
  const char* name = "";
  float sun_elevation_deg = 60;  // height of the sun above the horizon
  float sun_azimuth_deg = 30;    // world azimuth (0 = +x, counter-clockwise)
  Rgb3 sun_colour;               // direct light
  Rgb3 ambient;                  // sky light
  Rgb3 sky_zenith, sky_horizon;  // sky gradient
  float cloudiness = 0;          // 0 clear .. 1 overcast: cloud texture in the sky, softer shadows
  float wetness = 0;             // 0 dry .. 1 soaked: darker, reflective road
  float puddles = 0;             // fraction of the road covered by mirror-like puddles
  float rain = 0;                // 0 none .. 1 hard: density of rain streaks
  float fog_density = 0;         // extinction per metre
  Rgb3 fog_colour;
  float noise_std = 0;           // sensor noise, in 8-bit levels
  float exposure = 1;            // camera gain on the linear colour (auto exposure)
};

// Parameters of weather `id` (0..14). InvalidArgument for any other id.
Result<WeatherParams> GetWeather(int id);
// CARLA's name of weather `id` ("ClearNoon"), or "" for an unknown id.
std::string_view WeatherName(int id);
// Weather id of a CARLA name, or NotFound listing the valid names.
Result<int> WeatherByName(std::string_view name);

}  // namespace vabs::sim
