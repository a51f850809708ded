// The weather table: CARLA's 15 presets (ids and names of CARLA 0.8.4), each built from the
// numbers CARLA publishes for it (cloudiness, precipitation, precipitation deposits and sun
// altitude, from WeatherParameters.cpp of CARLA 0.9.5) through one mapping to the renderer's
// lighting, sky, wetness, rain, fog and sensor noise. Nothing here is tuned to an agent's
// result: a sunset is CARLA's, a low sun (15°) in daylight with warm light and a glowing horizon;
// noon has the sun at 75°.
#include "sim/weather.h"

#include <algorithm>
#include <cmath>
#include <string>

namespace vabs::sim {
namespace {

// One preset as CARLA publishes it; the percentages are CARLA's 0..100 scales.
struct CarlaPreset {
  int id;
  const char* name;
  float cloudiness;     // %
  float precipitation;  // %, rain intensity
  float deposits;       // %, puddles and water on the road
  float sun_altitude_deg;
};

// CARLA 0.9.5's presets (cloudiness, precipitation, precipitation deposits, sun altitude);
// Default is CloudyNoon's light at CARLA 0.8's default cloud.
// clang-format off
constexpr CarlaPreset kPresets[kNumWeathers] = {
    // id  name               cloud  rain  deposits  sun
    {0,  "Default",          30,    0,    0,        75},
    {1,  "ClearNoon",        15,    0,    0,        75},
    {2,  "CloudyNoon",       80,    0,    0,        75},
    {3,  "WetNoon",          20,    0,    50,       75},
    {4,  "WetCloudyNoon",    80,    0,    50,       75},
    {5,  "MidRainyNoon",     80,    30,   50,       75},
    {6,  "HardRainNoon",     90,    60,   100,      75},
    {7,  "SoftRainNoon",     70,    15,   50,       75},
    {8,  "ClearSunset",      15,    0,    0,        15},
    {9,  "CloudySunset",     80,    0,    0,        15},
    {10, "WetSunset",        20,    0,    50,       15},
    {11, "WetCloudySunset",  80,    0,    50,       15},
    {12, "MidRainSunset",    80,    30,   50,       15},
    {13, "HardRainSunset",   80,    60,   100,      15},
    {14, "SoftRainSunset",   90,    15,   50,       15},
};
// clang-format on

// CARLA's heaviest rain (60 %) is our hardest rain (1.0).
constexpr float kHardestPrecipitation = 60.0f;
// Below about this altitude the light is a sunset's: warm sun, an orange horizon.
constexpr float kSunsetBelowDeg = 30.0f;

// The sky and light of a clear day with the sun at `altitude`.
WeatherParams ClearSky(const CarlaPreset& p) {
  WeatherParams w;
  w.id = p.id;
  w.name = p.name;
  w.sun_elevation_deg = p.sun_altitude_deg;
  if (p.sun_altitude_deg >= kSunsetBelowDeg) {
    w.sun_azimuth_deg = 35;
    w.sun_colour = {1.00f, 0.97f, 0.90f};
    w.ambient = {0.42f, 0.46f, 0.55f};
    w.sky_zenith = {0.20f, 0.42f, 0.85f};
    w.sky_horizon = {0.68f, 0.80f, 0.95f};
    w.fog_colour = {0.75f, 0.80f, 0.88f};
    w.fog_density = 0.002f;
    w.noise_std = 1.5f;
  } else {
    // A low sun through a long path of air: its direct light is warm and weaker, the sky
    // still bright (daylight), orange towards the horizon.
    w.sun_azimuth_deg = 200;
    w.sun_colour = {1.10f, 0.80f, 0.50f};
    w.ambient = {0.46f, 0.40f, 0.40f};
    w.sky_zenith = {0.32f, 0.42f, 0.68f};
    w.sky_horizon = {1.00f, 0.70f, 0.45f};
    w.fog_colour = {0.90f, 0.68f, 0.50f};
    w.fog_density = 0.003f;
    w.noise_std = 2.0f;
  }
  return w;
}

// Overcast: the sun fades into ambient light, the sky turns grey. CARLA's clear presets have
// 15–20 % cloud, which reads as clear: the cover counts from 10 %.
void AddCloud(float cloudiness_pct, WeatherParams* w) {
  const float amount = std::clamp((cloudiness_pct - 10.0f) / 90.0f, 0.0f, 1.0f);
  w->cloudiness = amount;
  const float k = 1.0f - 0.75f * amount;
  w->sun_colour = {w->sun_colour.r * k, w->sun_colour.g * k, w->sun_colour.b * k};
  auto grey = [amount](Rgb3 c, float level) {
    return Rgb3{c.r + (level - c.r) * amount, c.g + (level - c.g) * amount,
                c.b + (level - c.b) * amount};
  };
  w->sky_zenith = grey(w->sky_zenith, 0.50f);
  w->sky_horizon = grey(w->sky_horizon, 0.66f);
  w->ambient = grey(w->ambient, 0.50f);
  w->fog_colour = grey(w->fog_colour, 0.62f);
}

// Rain: streaks, haze, sensor noise and a darker sky; the road gets wet from the rain and
// from the deposits (puddles).
void AddWater(float precipitation_pct, float deposits_pct, WeatherParams* w) {
  const float rain = std::min(1.0f, precipitation_pct / kHardestPrecipitation);
  const float deposits = deposits_pct / 100.0f;
  w->rain = rain;
  w->wetness = std::min(1.0f, 1.4f * deposits + 0.5f * rain);
  w->puddles = 0.45f * deposits;
  // Rain haze: visibility about 250 m in the hardest rain (extinction 3 / 250 m).
  w->fog_density += 0.012f * rain;
  w->noise_std += 3.0f * rain;
  const float k = 1.0f - 0.35f * rain;
  w->ambient = {w->ambient.r * k, w->ambient.g * k, w->ambient.b * k};
  w->sky_zenith = {w->sky_zenith.r * k, w->sky_zenith.g * k, w->sky_zenith.b * k};
  w->sky_horizon = {w->sky_horizon.r * k, w->sky_horizon.g * k, w->sky_horizon.b * k};
}

// Luminance of the light on flat ground: the sky's ambient plus the sun at its elevation.
float GroundLight(const WeatherParams& w) {
  const float sun = std::max(0.0f, std::sin(w.sun_elevation_deg * 0.017453292f));
  auto luma = [](Rgb3 c) { return 0.299f * c.r + 0.587f * c.g + 0.114f * c.b; };
  return luma(w.ambient) + sun * luma(w.sun_colour);
}

// The camera's auto exposure, as CARLA's (Unreal's eye adaptation): a dim scene is brightened,
// only part of the way (the square root of the light ratio) and at most twice, so a rainy
// sunset stays darker than noon but its markings stay readable.
constexpr float kMaxExposure = 2.0f;
float AutoExposure(const WeatherParams& w, float reference_light) {
  return std::clamp(std::sqrt(reference_light / GroundLight(w)), 1.0f, kMaxExposure);
}

std::array<WeatherParams, kNumWeathers> MakeTable() {
  std::array<WeatherParams, kNumWeathers> t;
  for (const CarlaPreset& p : kPresets) {
    WeatherParams w = ClearSky(p);
    AddCloud(p.cloudiness, &w);
    AddWater(p.precipitation, p.deposits, &w);
    t[p.id] = w;
  }
  const float reference = GroundLight(t[1]);  // ClearNoon's exposure is the camera's base
  for (WeatherParams& w : t) w.exposure = AutoExposure(w, reference);
  return t;
}

const std::array<WeatherParams, kNumWeathers>& Table() {
  static const std::array<WeatherParams, kNumWeathers> table = MakeTable();  // immutable
  return table;
}

}  // namespace

Result<WeatherParams> GetWeather(int id) {
  if (id < 0 || id >= kNumWeathers) {
    return Status::InvalidArgument("weather " + std::to_string(id) +
                                   ": unknown; use a CARLA 0.8.4 weather id 0..14");
  }
  return Table()[id];
}

std::string_view WeatherName(int id) {
  if (id < 0 || id >= kNumWeathers) return "";
  return Table()[id].name;
}

Result<int> WeatherByName(std::string_view name) {
  std::string names;
  for (const auto& w : Table()) {
    if (name == w.name) return w.id;
    names += names.empty() ? "" : ", ";
    names += w.name;
  }
  return Status::NotFound("weather \"" + std::string(name) + "\": unknown; valid: " + names);
}

}  // namespace vabs::sim
