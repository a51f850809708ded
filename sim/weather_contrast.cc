#include "sim/weather_contrast.h"

#include "sim/classes.h"
#include "sim/expert.h"
#include "sim/nocrash.h"
#include "sim/weather.h"
#include "sim/world.h"

namespace vabs::sim {
namespace {

constexpr uint64_t kProbeSeed = 0x77ea7e5;  // the probe's worlds: fixed, shared by all weathers

double Luma(const uint8_t* rgb) { return 0.299 * rgb[0] + 0.587 * rgb[1] + 0.114 * rgb[2]; }

}  // namespace

Result<std::vector<Pose2D>> ProbePoses(const WeatherProbe& probe) {
  if (probe.routes < 1 || probe.per_route < 1 || probe.every_steps < 1) {
    return Status::InvalidArgument("weather probe: routes, per_route and every_steps must be >= 1");
  }
  VABS_ASSIGN_OR_RETURN(std::shared_ptr<const Town> town, LoadTown(probe.town));
  VABS_ASSIGN_OR_RETURN(std::vector<Route> routes, LoadRoutes(*town));
  std::vector<Pose2D> poses;
  for (int r = 0; r < probe.routes && r < static_cast<int>(routes.size()); ++r) {
    VABS_ASSIGN_OR_RETURN(World world, World::Create(town, Density::kEmpty, kProbeSeed, routes[r]));
    Expert expert;
    int taken = 0;
    for (int step = 1; taken < probe.per_route && !world.done(); ++step) {
      world.Step(expert.Act(world));
      if (step % probe.every_steps != 0) continue;
      const Pose& p = world.ego().pose;
      poses.push_back({static_cast<float>(p.position.x), static_cast<float>(p.position.y),
                       static_cast<float>(p.yaw_rad)});
      ++taken;
    }
  }
  return poses;
}

Result<std::vector<WeatherLook>> MeasureWeathers(const WeatherProbe& probe,
                                                 const std::vector<int>& weathers) {
  for (int w : weathers) VABS_RETURN_IF_ERROR(GetWeather(w).status());
  VABS_ASSIGN_OR_RETURN(std::vector<Pose2D> poses, ProbePoses(probe));
  VABS_ASSIGN_OR_RETURN(std::shared_ptr<const Town> town, LoadTown(probe.town));
  const StaticScene scene = BuildStaticScene(*town);
  const DynamicScene empty;
  const CameraSpec camera = FrontCamera(probe.width, probe.height);
  Renderer renderer;
  Frame frame;
  std::vector<WeatherLook> out;
  for (int w : weathers) {
    WeatherLook look;
    look.weather = w;
    look.name = std::string(WeatherName(w));
    look.sun_elevation_deg = GetWeather(w)->sun_elevation_deg;
    double sum[3] = {0, 0, 0};  // road, lane marking, sidewalk
    int64_t count[3] = {0, 0, 0};
    double rgb_sum[3] = {0, 0, 0};
    int64_t pixels = 0;
    for (size_t k = 0; k < poses.size(); ++k) {
      RenderOptions options;
      options.weather = w;
      options.seed = kProbeSeed;
      options.step = static_cast<int64_t>(k);
      VABS_RETURN_IF_ERROR(renderer.Render(scene, empty, poses[k], camera, options, &frame));
      const size_t n = static_cast<size_t>(frame.width) * frame.height;
      for (size_t p = 0; p < n; ++p) {
        const uint8_t* c = &frame.rgb[3 * p];
        for (int ch = 0; ch < 3; ++ch) rgb_sum[ch] += c[ch];
        const uint8_t l = frame.labels[p];
        const int slot = l == label::kRoad          ? 0
                         : l == label::kLaneMarking ? 1
                         : l == label::kSidewalk    ? 2
                                                    : -1;
        if (slot < 0) continue;
        sum[slot] += Luma(c);
        ++count[slot];
      }
      pixels += static_cast<int64_t>(n);
      ++look.frames;
    }
    if (count[0] == 0 || count[1] == 0 || count[2] == 0 || pixels == 0) {
      return Status::Internal("weather probe of " + probe.town +
                              ": the frames show no road, lane marking or sidewalk");
    }
    look.road_luma = sum[0] / count[0];
    look.lane_minus_road = sum[1] / count[1] - look.road_luma;
    look.sidewalk_minus_road = sum[2] / count[2] - look.road_luma;
    look.mean_r = rgb_sum[0] / pixels;
    look.mean_g = rgb_sum[1] / pixels;
    look.mean_b = rgb_sum[2] / pixels;
    out.push_back(look);
  }
  return out;
}

}  // namespace vabs::sim
