// Times World::Step alone (the expert's Act is timed apart) over whole NoCrash episodes driven by
// the expert, so the traffic is in its usual state: moving, queueing at lights, crossing.
#include "bench/bench_sim.h"

#include <chrono>
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "sim/expert.h"
#include "sim/nocrash.h"
#include "shared/command_line.h"

namespace vabs::bench {

int RunBenchSim(int argc, char** argv) {
  CLI::App app{"Simulator world steps per second (no camera, single thread), one JSON line per density"};
  std::string town_name = "Town02";
  std::vector<std::string> densities = {"empty", "regular", "dense"};
  int64_t min_steps = 20000;
  app.option_defaults()->always_capture_default();
  app.add_option("--town", town_name, "Town01 or Town02");
  app.add_option("--densities", densities, "densities");
  app.add_option("--steps", min_steps, "world steps to time per density (at least)")
      ->check(CLI::Range(int64_t{1}, int64_t{1000000000}));
  if (int rc = ParseCommandLine(app, argc, argv); rc >= 0) return rc;
  auto town = sim::LoadTown(town_name);
  if (!town.ok()) {
    std::fprintf(stderr, "vabs bench sim: %s\n", town.status().ToString().c_str());
    return 2;
  }
  auto routes = sim::LoadRoutes(**town);
  if (!routes.ok()) {
    std::fprintf(stderr, "vabs bench sim: %s\n", routes.status().ToString().c_str());
    return 1;
  }
  using Clock = std::chrono::steady_clock;
  for (const std::string& name : densities) {
    auto density = sim::ParseDensity(name);
    if (!density.ok()) {
      std::fprintf(stderr, "vabs bench sim: %s\n", density.status().ToString().c_str());
      return 2;
    }
    int64_t steps = 0, episodes = 0;
    double step_s = 0, expert_s = 0, create_s = 0;
    for (int k = 0; steps < min_steps; ++k, ++episodes) {
      const auto t0 = Clock::now();
      auto world = sim::World::Create(*town, *density, 1000 + k, (*routes)[k % routes->size()]);
      if (!world.ok()) {
        std::fprintf(stderr, "vabs bench sim: %s\n", world.status().ToString().c_str());
        return 1;
      }
      create_s += std::chrono::duration<double>(Clock::now() - t0).count();
      sim::Expert expert;
      while (!world->done()) {
        const auto a = Clock::now();
        const sim::Controls c = expert.Act(*world);
        const auto b = Clock::now();
        world->Step(c);
        const auto e = Clock::now();
        expert_s += std::chrono::duration<double>(b - a).count();
        step_s += std::chrono::duration<double>(e - b).count();
        ++steps;
      }
    }
    nlohmann::json j = {{"bench", "sim"},
                        {"town", town_name},
                        {"density", name},
                        {"steps", steps},
                        {"episodes", episodes},
                        {"steps_per_s", std::round(steps / step_s)},
                        {"step_us", step_s / steps * 1e6},
                        {"expert_us", expert_s / steps * 1e6},
                        {"create_ms", create_s / episodes * 1e3},
                        {"threads", 1}};
    std::printf("%s\n", j.dump().c_str());
  }
  return 0;
}

}  // namespace vabs::bench
