// The weather table: CARLA 0.8.4's 15 presets, tuned so that noon / sunset and dry / wet / rain
// read clearly differently in RGB (the test weathers must be unlike the train ones).
#include "sim/weather.h"

#include <string>

namespace vabs::sim {
namespace {

// Building blocks for the presets: a sky and light for noon and for sunset, then overcast and
// rain variants of each.
WeatherParams Noon(int id, const char* name) {
  WeatherParams w;
  w.id = id;
  w.name = name;
  w.sun_elevation_deg = 68;
  w.sun_azimuth_deg = 35;
  w.sun_colour = {1.00f, 0.97f, 0.90f};
  w.ambient = {0.42f, 0.46f, 0.55f};
  w.sky_zenith = {0.20f, 0.42f, 0.85f};
  w.sky_horizon = {0.68f, 0.80f, 0.95f};
  w.fog_colour = {0.75f, 0.80f, 0.88f};
  w.fog_density = 0.002f;
  w.noise_std = 1.5f;
  return w;
}

WeatherParams Sunset(int id, const char* name) {
  WeatherParams w;
  w.id = id;
  w.name = name;
  w.sun_elevation_deg = 12;
  w.sun_azimuth_deg = 200;
  w.sun_colour = {1.05f, 0.78f, 0.48f};
  w.ambient = {0.42f, 0.36f, 0.36f};
  w.sky_zenith = {0.32f, 0.42f, 0.68f};
  w.sky_horizon = {1.00f, 0.70f, 0.45f};
  w.fog_colour = {0.90f, 0.68f, 0.50f};
  w.fog_density = 0.003f;
  w.noise_std = 2.0f;
  return w;
}

// The wet and rainy sunsets are later and darker: the sun at the horizon, deep orange light
// under a violet sky (CARLA's are similarly dim).
WeatherParams Dusk(WeatherParams w) {
  w.sun_elevation_deg = 4;
  w.sun_colour = {1.10f, 0.45f, 0.18f};
  w.ambient = {0.22f, 0.15f, 0.22f};
  w.sky_zenith = {0.16f, 0.12f, 0.34f};
  w.sky_horizon = {0.95f, 0.42f, 0.22f};
  w.fog_colour = {0.70f, 0.36f, 0.26f};
  w.fog_density = 0.006f;
  w.noise_std = 3.0f;
  return w;
}

// Overcast: the sun fades into ambient light, the sky turns grey.
WeatherParams Cloudy(WeatherParams w, float amount) {
  w.cloudiness = amount;
  const float k = 1.0f - 0.75f * amount;
  w.sun_colour = {w.sun_colour.r * k, w.sun_colour.g * k, w.sun_colour.b * k};
  auto grey = [amount](Rgb3 c, float level) {
    return Rgb3{c.r + (level - c.r) * amount, c.g + (level - c.g) * amount,
                c.b + (level - c.b) * amount};
  };
  w.sky_zenith = grey(w.sky_zenith, 0.50f);
  w.sky_horizon = grey(w.sky_horizon, 0.66f);
  w.ambient = grey(w.ambient, 0.50f);
  w.fog_colour = grey(w.fog_colour, 0.62f);
  return w;
}

WeatherParams Wet(WeatherParams w, float wetness, float puddles) {
  w.wetness = wetness;
  w.puddles = puddles;
  return w;
}

WeatherParams Rain(WeatherParams w, float rain) {
  w.rain = rain;
  w.wetness = 0.6f + 0.4f * rain;
  w.puddles = 0.15f + 0.35f * rain;
  w.fog_density += 0.025f * rain;
  w.noise_std += 3.0f * rain;
  const float k = 1.0f - 0.35f * rain;
  w.ambient = {w.ambient.r * k, w.ambient.g * k, w.ambient.b * k};
  w.sky_zenith = {w.sky_zenith.r * k, w.sky_zenith.g * k, w.sky_zenith.b * k};
  w.sky_horizon = {w.sky_horizon.r * k, w.sky_horizon.g * k, w.sky_horizon.b * k};
  return w;
}

std::array<WeatherParams, kNumWeathers> MakeTable() {
  std::array<WeatherParams, kNumWeathers> t;
  t[0] = Cloudy(Noon(0, "Default"), 0.3f);
  t[1] = Noon(1, "ClearNoon");
  t[2] = Cloudy(Noon(2, "CloudyNoon"), 0.8f);
  t[3] = Wet(Noon(3, "WetNoon"), 0.7f, 0.25f);
  t[4] = Wet(Cloudy(Noon(4, "WetCloudyNoon"), 0.8f), 0.7f, 0.3f);
  t[5] = Rain(Cloudy(Noon(5, "MidRainyNoon"), 0.9f), 0.6f);
  t[6] = Rain(Cloudy(Noon(6, "HardRainNoon"), 1.0f), 1.0f);
  t[7] = Rain(Cloudy(Noon(7, "SoftRainNoon"), 0.7f), 0.3f);
  t[8] = Sunset(8, "ClearSunset");
  t[9] = Cloudy(Sunset(9, "CloudySunset"), 0.7f);
  t[10] = Wet(Dusk(Sunset(10, "WetSunset")), 0.9f, 0.45f);
  t[11] = Wet(Cloudy(Dusk(Sunset(11, "WetCloudySunset")), 0.7f), 0.8f, 0.35f);
  t[12] = Rain(Cloudy(Dusk(Sunset(12, "MidRainSunset")), 0.8f), 0.6f);
  t[13] = Rain(Cloudy(Dusk(Sunset(13, "HardRainSunset")), 1.0f), 1.0f);
  t[14] = Rain(Cloudy(Dusk(Sunset(14, "SoftRainSunset")), 0.55f), 0.35f);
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
