// The weather table against CARLA's presets and the camera: in every weather the lane marking
// stands out from the road (at least a quarter of ClearNoon's contrast, in both towns and at
// both study resolutions), sunsets are a low, warm sun in daylight, and `vabs sim weathers`
// prints one JSON line per (town, size, weather).
#include "sim/weather.h"

#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "sim/render_commands.h"
#include "sim/weather_contrast.h"

namespace vabs::sim {
namespace {

std::vector<int> AllWeathers() {
  std::vector<int> all;
  for (int w = 0; w < kNumWeathers; ++w) all.push_back(w);
  return all;
}

bool IsSunset(int id) { return std::string(WeatherName(id)).find("Sunset") != std::string::npos; }

class WeatherLookTest : public ::testing::TestWithParam<std::tuple<const char*, int, int>> {};

TEST_P(WeatherLookTest, LaneMarkingsStandOutInEveryWeather) {
  WeatherProbe probe;
  probe.town = std::get<0>(GetParam());
  probe.width = std::get<1>(GetParam());
  probe.height = std::get<2>(GetParam());
  probe.routes = 4;
  probe.per_route = 2;
  auto looks = MeasureWeathers(probe, AllWeathers());
  ASSERT_TRUE(looks.ok()) << looks.status().ToString();
  ASSERT_EQ(looks->size(), static_cast<size_t>(kNumWeathers));
  const WeatherLook& noon = (*looks)[1];
  ASSERT_EQ(noon.name, "ClearNoon");
  ASSERT_GT(noon.lane_minus_road, 60.0) << "ClearNoon's markings are barely visible";
  for (const WeatherLook& l : *looks) {
    EXPECT_GE(l.lane_minus_road, 0.25 * noon.lane_minus_road)
        << l.name << ": lane marking " << l.lane_minus_road << " above the road, ClearNoon "
        << noon.lane_minus_road;
    EXPECT_GT(l.sidewalk_minus_road, 0.0) << l.name << ": the sidewalk is darker than the road";
    EXPECT_GT(l.road_luma, 30.0) << l.name << ": the road is nearly black (night, not a weather)";
  }
}

INSTANTIATE_TEST_SUITE_P(TownsAndSizes, WeatherLookTest,
                         ::testing::Values(std::make_tuple("Town01", 100, 44),
                                           std::make_tuple("Town02", 100, 44),
                                           std::make_tuple("Town02", 200, 88)));

TEST(WeatherTable, SunsetsAreALowWarmSunInDaylight) {
  WeatherProbe probe;
  probe.town = "Town02";
  probe.routes = 4;
  probe.per_route = 2;
  auto looks = MeasureWeathers(probe, AllWeathers());
  ASSERT_TRUE(looks.ok()) << looks.status().ToString();
  const WeatherLook& noon = (*looks)[1];
  for (const WeatherLook& l : *looks) {
    const WeatherParams w = GetWeather(l.weather).value();
    if (IsSunset(l.weather)) {
      // CARLA puts the sun at 15° in every sunset preset (20° in older releases).
      EXPECT_GE(w.sun_elevation_deg, 10.0f) << l.name;
      EXPECT_LE(w.sun_elevation_deg, 20.0f) << l.name;
      EXPECT_GT(w.sun_colour.r, 1.3f * w.sun_colour.b) << l.name << ": the sun is not warm";
      EXPECT_GT(l.mean_r / l.mean_b, noon.mean_r / noon.mean_b + 0.1)
          << l.name << ": the frames are not warmer than ClearNoon's";
      EXPECT_GT(l.road_luma, 0.5 * noon.road_luma) << l.name << ": dusk, not a sunset";
    } else {
      EXPECT_GE(w.sun_elevation_deg, 60.0f) << l.name;
    }
  }
  // The NoCrash test weathers are the wet and the rainy sunset.
  EXPECT_EQ(WeatherName(kTestWeathers[0]), "WetSunset");
  EXPECT_EQ(WeatherName(kTestWeathers[1]), "SoftRainSunset");
  const WeatherParams wet = GetWeather(10).value(), rain = GetWeather(14).value();
  EXPECT_GT(wet.wetness, 0.5f);
  EXPECT_GT(wet.puddles, 0.0f);
  EXPECT_EQ(wet.rain, 0.0f);
  EXPECT_GT(rain.rain, 0.0f);
  EXPECT_GT(rain.cloudiness, 0.6f);
}

TEST(WeatherTable, DimWeathersAreExposedLongerButStayDarker) {
  const float noon = GetWeather(1)->exposure;
  EXPECT_EQ(noon, 1.0f);
  for (int w = 0; w < kNumWeathers; ++w) {
    const WeatherParams p = GetWeather(w).value();
    EXPECT_GE(p.exposure, 1.0f) << p.name;
    EXPECT_LE(p.exposure, 2.0f) << p.name;
  }
  EXPECT_GT(GetWeather(13)->exposure, GetWeather(8)->exposure);  // rain under cloud is dimmer
}

TEST(WeathersCommand, PrintsOneJsonLinePerTownSizeAndWeather) {
  const char* argv[] = {"weathers", "--sizes",     "64x32", "--routes",
                        "1",        "--per-route", "1",     "--json"};
  ::testing::internal::CaptureStdout();
  const int rc = RunSimWeathersCommand(8, const_cast<char**>(argv));
  const std::string out = ::testing::internal::GetCapturedStdout();
  EXPECT_EQ(rc, 0);
  int lines = 0;
  size_t from = 0;
  while (from < out.size()) {
    const size_t end = out.find('\n', from);
    const std::string line = out.substr(from, end - from);
    EXPECT_NE(line.find("\"lane_minus_road\""), std::string::npos) << line;
    EXPECT_NE(line.find("\"width\":64"), std::string::npos) << line;
    ++lines;
    if (end == std::string::npos) break;
    from = end + 1;
  }
  EXPECT_EQ(lines, 2 * kNumWeathers);
  const char* bad[] = {"weathers", "--sizes", "100by44"};
  EXPECT_EQ(RunSimWeathersCommand(3, const_cast<char**>(bad)), 2);
}

}  // namespace
}  // namespace vabs::sim
