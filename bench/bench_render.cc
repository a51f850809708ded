// Times the front camera over a NoCrash episode driven by the expert (dense Town02 by default),
// so the frames hold the usual traffic: queues at lights, pedestrians, oncoming cars. The world
// step and the expert are not timed; the scene adapter (BuildDynamicScene) and Render are.
#include "bench/bench_render.h"

#include <time.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "shared/exit_code.h"
#include "sim/camera.h"
#include "sim/expert.h"
#include "sim/nocrash.h"
#include "sim/scene.h"
#include "sim/weather.h"
#include "shared/command_line.h"

namespace vabs::bench {
namespace {

// CPU time of this thread: less disturbed than wall time when other processes share the cores.
double ThreadCpuS() {
  timespec t;
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return t.tv_sec + 1e-9 * t.tv_nsec;
}

int Fail(const Status& s) {
  std::fprintf(stderr, "vabs bench render: %s\n", s.ToString().c_str());
  return ExitCodeOf(s);
}

// The flags of `vabs bench render`.
struct RenderFlags {
  std::string town_name = "Town02", density_name = "dense";
  int frames = 3000, width = 200, height = 88, route = 0;
  std::vector<int> weathers = {1, 3, 6, 8, 10, 14};
  bool json = true;
};

void AddRenderFlags(CLI::App& app, RenderFlags& f) {
  app.option_defaults()->always_capture_default();
  app.add_option("--town", f.town_name, "Town01 or Town02");
  app.add_option("--density", f.density_name, "empty, regular or dense");
  app.add_option("--frames", f.frames, "frames to time")->check(CLI::Range(1, 10000000));
  app.add_option("--width", f.width, "image width")->check(CLI::Range(16, 2048));
  app.add_option("--height", f.height, "image height")->check(CLI::Range(16, 2048));
  app.add_option("--route", f.route, "NoCrash route of the episode")
      ->check(CLI::Range(0, sim::kNoCrashRoutes - 1));
  app.add_option("--weathers", f.weathers, "weathers cycled frame by frame")
      ->check(CLI::Range(0, 14));
  app.add_flag("--json", f.json, "(the output is always one JSON line)");
}

// What the timed frames add up to. Full-frame times are kept per weather too: wet weathers
// cost more (reflections, rain), so the overall figure alone can hide one below target.
struct RenderTimes {
  struct PerWeather {
    int frames = 0;
    double wall = 0, cpu = 0;
  };
  double full_wall = 0, full_cpu = 0, geom_wall = 0, geom_cpu = 0;
  int64_t boxes = 0, episodes = 0;
  size_t things = 0;  // dynamic primitives of the last frame
  std::vector<PerWeather> per_weather;
};

// One frame of `world` timed twice: the full frame, then the same frame without RGB
// (geometry, labels, depth, boxes). The scene adapter is timed with the renderer.
Status TimeFrame(const sim::World& world, const sim::StaticScene& scene,
                 const sim::CameraSpec& camera, sim::RenderOptions options, size_t weather_index,
                 sim::Renderer& renderer, sim::DynamicScene& dynamic, sim::Frame& frame,
                 RenderTimes& t) {
  using Clock = std::chrono::steady_clock;
  const sim::Pose& p = world.ego().pose;
  const sim::Pose2D ego{static_cast<float>(p.position.x), static_cast<float>(p.position.y),
                        static_cast<float>(p.yaw_rad)};
  auto w0 = Clock::now();
  double c0 = ThreadCpuS();
  sim::BuildDynamicScene(world, scene, &dynamic);
  Status st = renderer.Render(scene, dynamic, ego, camera, options, &frame);
  const double cpu = ThreadCpuS() - c0;
  const double wall = std::chrono::duration<double>(Clock::now() - w0).count();
  t.full_cpu += cpu;
  t.full_wall += wall;
  t.per_weather[weather_index].frames += 1;
  t.per_weather[weather_index].cpu += cpu;
  t.per_weather[weather_index].wall += wall;
  VABS_RETURN_IF_ERROR(st);
  t.boxes += static_cast<int64_t>(frame.boxes.size());
  options.rgb = false;
  w0 = Clock::now();
  c0 = ThreadCpuS();
  sim::BuildDynamicScene(world, scene, &dynamic);
  st = renderer.Render(scene, dynamic, ego, camera, options, &frame);
  t.geom_cpu += ThreadCpuS() - c0;
  t.geom_wall += std::chrono::duration<double>(Clock::now() - w0).count();
  return st;
}

// Drives expert episodes of the stored route (seeds 1, 2, ...) until --frames frames are
// timed, the weathers cycled frame by frame.
Result<RenderTimes> TimeEpisodes(const RenderFlags& f,
                                 const std::shared_ptr<const sim::Town>& town,
                                 sim::Density density, const sim::Route& route,
                                 const sim::StaticScene& scene, const sim::CameraSpec& camera) {
  sim::Renderer renderer;
  sim::Frame frame;
  sim::DynamicScene dynamic;
  RenderTimes t;
  t.per_weather.resize(f.weathers.size());
  uint64_t seed = 1;
  for (int done = 0; done < f.frames;) {
    VABS_ASSIGN_OR_RETURN(auto world, sim::World::Create(town, density, seed++, route));
    ++t.episodes;
    sim::Expert expert;
    while (!world.done() && done < f.frames) {
      sim::RenderOptions options;
      const size_t wi = done % f.weathers.size();
      options.weather = f.weathers[wi];
      options.seed = world.seed();
      options.step = world.step_count();
      VABS_RETURN_IF_ERROR(
          TimeFrame(world, scene, camera, options, wi, renderer, dynamic, frame, t));
      ++done;
      world.Step(expert.Act(world));
    }
  }
  t.things = dynamic.things.size();
  return t;
}

nlohmann::json RenderJson(const RenderFlags& f, const sim::StaticScene& scene,
                          const RenderTimes& t) {
  const int frames = f.frames;
  nlohmann::json j = {{"bench", "render"},
                      {"town", f.town_name},
                      {"density", f.density_name},
                      {"camera", "front"},
                      {"width", f.width},
                      {"height", f.height},
                      {"frames", frames},
                      {"episodes", t.episodes},
                      {"static_boxes", scene.boxes.size()},
                      {"things", t.things},
                      {"boxes_per_frame", std::round(10.0 * t.boxes / frames) / 10},
                      {"frames_per_s", std::round(frames / t.full_wall)},
                      {"frame_us", std::round(t.full_wall / frames * 1e7) / 10},
                      {"frames_per_cpu_s", std::round(frames / t.full_cpu)},
                      {"no_rgb_frames_per_s", std::round(frames / t.geom_wall)},
                      {"no_rgb_frames_per_cpu_s", std::round(frames / t.geom_cpu)},
                      {"threads", 1}};
  nlohmann::json by_weather = nlohmann::json::array();
  for (size_t k = 0; k < f.weathers.size(); ++k) {
    const RenderTimes::PerWeather& pw = t.per_weather[k];
    if (pw.frames == 0) continue;
    by_weather.push_back({{"weather", f.weathers[k]},
                          {"name", sim::WeatherName(f.weathers[k])},
                          {"frames", pw.frames},
                          {"frames_per_s", std::round(pw.frames / pw.wall)},
                          {"frames_per_cpu_s", std::round(pw.frames / pw.cpu)}});
  }
  j["per_weather"] = by_weather;
  return j;
}

}  // namespace

int RunBenchRender(int argc, char** argv) {
  CLI::App app{"Front-camera frames per second (RGB + labels + depth + boxes), single thread"};
  RenderFlags f;
  AddRenderFlags(app, f);
  if (int rc = ParseCommandLine(app, argc, argv); rc >= 0) return rc;
  if (f.frames < 1 || f.weathers.empty()) {
    return Fail(Status::InvalidArgument("--frames must be >= 1 and --weathers non-empty"));
  }
  auto town = sim::LoadTown(f.town_name);
  if (!town.ok()) return Fail(town.status());
  auto density = sim::ParseDensity(f.density_name);
  if (!density.ok()) return Fail(density.status());
  auto stored_route = sim::LoadRoute(**town, f.route);
  if (!stored_route.ok()) return Fail(stored_route.status());
  const sim::StaticScene scene = sim::BuildStaticScene(**town);
  const sim::CameraSpec camera = sim::FrontCamera(f.width, f.height);
  auto times = TimeEpisodes(f, *town, *density, *stored_route, scene, camera);
  if (!times.ok()) return Fail(times.status());
  std::printf("%s\n", RenderJson(f, scene, *times).dump().c_str());
  return 0;
}

}  // namespace vabs::bench
