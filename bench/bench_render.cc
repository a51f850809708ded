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

}  // namespace

int RunBenchRender(int argc, char** argv) {
  CLI::App app{"Front-camera frames per second (RGB + labels + depth + boxes), single thread"};
  std::string town_name = "Town02", density_name = "dense";
  int frames = 3000, width = 200, height = 88, route = 0;
  std::vector<int> weathers = {1, 3, 6, 8, 10, 14};
  bool json = true;
  app.option_defaults()->always_capture_default();
  app.add_option("--town", town_name, "Town01 or Town02");
  app.add_option("--density", density_name, "empty, regular or dense");
  app.add_option("--frames", frames, "frames to time")->check(CLI::Range(1, 10000000));
  app.add_option("--width", width, "image width")->check(CLI::Range(16, 2048));
  app.add_option("--height", height, "image height")->check(CLI::Range(16, 2048));
  app.add_option("--route", route, "NoCrash route of the episode")
      ->check(CLI::Range(0, sim::kNoCrashRoutes - 1));
  app.add_option("--weathers", weathers, "weathers cycled frame by frame")
      ->check(CLI::Range(0, 14));
  app.add_flag("--json", json, "(the output is always one JSON line)");
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == 0 ? 0 : 2;
  }
  if (frames < 1 || weathers.empty()) {
    return Fail(Status::InvalidArgument("--frames must be >= 1 and --weathers non-empty"));
  }
  auto town = sim::LoadTown(town_name);
  if (!town.ok()) return Fail(town.status());
  auto density = sim::ParseDensity(density_name);
  if (!density.ok()) return Fail(density.status());
  auto stored_route = sim::LoadRoute(**town, route);
  if (!stored_route.ok()) return Fail(stored_route.status());
  const sim::StaticScene scene = sim::BuildStaticScene(**town);
  const sim::CameraSpec camera = sim::FrontCamera(width, height);

  using Clock = std::chrono::steady_clock;
  sim::Renderer renderer;
  sim::Frame frame;
  sim::DynamicScene dynamic;
  double full_wall = 0, full_cpu = 0, geom_wall = 0, geom_cpu = 0;
  int64_t boxes = 0, episodes = 0;
  // Full-frame times per weather: wet weathers cost more (reflections, rain), so the overall
  // figure alone can hide one below target.
  struct PerWeather {
    int frames = 0;
    double wall = 0, cpu = 0;
  };
  std::vector<PerWeather> per_weather(weathers.size());
  uint64_t seed = 1;
  for (int done = 0; done < frames;) {
    auto world = sim::World::Create(*town, *density, seed++, *stored_route);
    if (!world.ok()) return Fail(world.status());
    ++episodes;
    sim::Expert expert;
    while (!world->done() && done < frames) {
      const sim::Pose& p = world->ego().pose;
      const sim::Pose2D ego{static_cast<float>(p.position.x), static_cast<float>(p.position.y),
                            static_cast<float>(p.yaw_rad)};
      sim::RenderOptions options;
      const size_t wi = done % weathers.size();
      options.weather = weathers[wi];
      options.seed = world->seed();
      options.step = world->step_count();
      // The full frame, then the same frame without RGB (geometry, labels, depth, boxes).
      auto w0 = Clock::now();
      double c0 = ThreadCpuS();
      sim::BuildDynamicScene(*world, scene, &dynamic);
      Status st = renderer.Render(scene, dynamic, ego, camera, options, &frame);
      const double cpu = ThreadCpuS() - c0;
      const double wall = std::chrono::duration<double>(Clock::now() - w0).count();
      full_cpu += cpu;
      full_wall += wall;
      per_weather[wi].frames += 1;
      per_weather[wi].cpu += cpu;
      per_weather[wi].wall += wall;
      if (!st.ok()) return Fail(st);
      boxes += static_cast<int64_t>(frame.boxes.size());
      options.rgb = false;
      w0 = Clock::now();
      c0 = ThreadCpuS();
      sim::BuildDynamicScene(*world, scene, &dynamic);
      st = renderer.Render(scene, dynamic, ego, camera, options, &frame);
      geom_cpu += ThreadCpuS() - c0;
      geom_wall += std::chrono::duration<double>(Clock::now() - w0).count();
      if (!st.ok()) return Fail(st);
      ++done;
      world->Step(expert.Act(*world));
    }
  }
  nlohmann::json j = {{"bench", "render"},
                      {"town", town_name},
                      {"density", density_name},
                      {"camera", "front"},
                      {"width", width},
                      {"height", height},
                      {"frames", frames},
                      {"episodes", episodes},
                      {"static_boxes", scene.boxes.size()},
                      {"things", dynamic.things.size()},
                      {"boxes_per_frame", std::round(10.0 * boxes / frames) / 10},
                      {"frames_per_s", std::round(frames / full_wall)},
                      {"frame_us", std::round(full_wall / frames * 1e7) / 10},
                      {"frames_per_cpu_s", std::round(frames / full_cpu)},
                      {"no_rgb_frames_per_s", std::round(frames / geom_wall)},
                      {"no_rgb_frames_per_cpu_s", std::round(frames / geom_cpu)},
                      {"threads", 1}};
  nlohmann::json by_weather = nlohmann::json::array();
  for (size_t k = 0; k < weathers.size(); ++k) {
    const PerWeather& pw = per_weather[k];
    if (pw.frames == 0) continue;
    by_weather.push_back({{"weather", weathers[k]},
                          {"name", sim::WeatherName(weathers[k])},
                          {"frames", pw.frames},
                          {"frames_per_s", std::round(pw.frames / pw.wall)},
                          {"frames_per_cpu_s", std::round(pw.frames / pw.cpu)}});
  }
  j["per_weather"] = by_weather;
  std::printf("%s\n", j.dump().c_str());
  return 0;
}

}  // namespace vabs::bench
