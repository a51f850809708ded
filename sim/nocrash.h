// The NoCrash protocol (docs/design.md): the stored routes, episodes and the routes × densities
// benchmark, for any agent that maps a World to Controls.
#pragma once

#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "shared/status.h"
#include "sim/world.h"

namespace vabs::sim {

inline constexpr int kNoCrashRoutes = 25;
// The seed the stored routes were generated from (sim/data/routes.json; `vabs sim routes`).
inline constexpr uint64_t kRouteSeed = 2020;

// The 25 stored routes of a town (embedded sim/data/routes.json). NotFound for another town,
// Corruption if the stored data does not fit the town.
Result<std::vector<Route>> LoadRoutes(const Town& town);
// One stored route by index; InvalidArgument naming the valid range if `route_id` is outside it.
Result<Route> LoadRoute(const Town& town, int route_id);
// Generates kNoCrashRoutes routes: random start/goal road positions (seeded), each path
// crossing at least one signalised junction and between 150 m and 650 m long.
std::vector<Route> GenerateRoutes(const Town& town, uint64_t seed);
// The routes.json text for both towns (what is stored; the test checks they match).
std::string RoutesJson(const std::vector<std::pair<const Town*, std::vector<Route>>>& towns);

// An agent: called once per step with the world, returns the controls to apply.
using AgentFn = std::function<Controls(const World&)>;
// Makes a fresh agent for one episode: "expert" (the autopilot), "expert_noisy" (with
// data-collection noise), "straight" (full throttle, no steering). InvalidArgument otherwise.
Result<AgentFn> MakeAgent(const std::string& name, uint64_t seed);

struct EpisodeResult {
  std::string town;
  int route = 0;
  Density density = Density::kEmpty;
  uint64_t seed = 0;
  Outcome outcome = Outcome::kRunning;
  int64_t steps = 0;
  double distance_m = 0;
  double route_length_m = 0;
  int red_lights = 0;
  // A collision while the ego stood still (CollisionEvent::ego_standing): traffic hit it.
  bool hit_while_stopped = false;
  std::string state_hash;
};

// Runs one episode to its end (success, collision or timeout).
Result<EpisodeResult> RunEpisode(std::shared_ptr<const Town> town, const Route& route,
                                 Density density, uint64_t seed, const AgentFn& agent);
// The same with the world's whole configuration (traffic behaviour such as reckless_share).
Result<EpisodeResult> RunEpisode(std::shared_ptr<const Town> town, const Route& route,
                                 const WorldConfig& config, const AgentFn& agent);

struct NoCrashRow {
  Density density = Density::kEmpty;
  int episodes = 0;
  int success = 0, collision = 0, timeout = 0;
  int collision_vehicle = 0, collision_pedestrian = 0, collision_static = 0;
  int hit_while_stopped = 0;  // of the collisions, those while the ego stood still
  int red_lights = 0;         // red lights run, summed over the episodes
  double success_rate() const { return episodes ? double(success) / episodes : 0; }
  double collision_rate() const { return episodes ? double(collision) / episodes : 0; }
  double timeout_rate() const { return episodes ? double(timeout) / episodes : 0; }
};

// All routes × the given densities with the named agent; episode seeds derive from `seed`,
// the route and the density. Runs on `threads` threads; results do not depend on it.
Result<std::vector<NoCrashRow>> RunNoCrash(std::shared_ptr<const Town> town,
                                           const std::vector<Density>& densities,
                                           const std::string& agent, uint64_t seed, int threads,
                                           std::vector<EpisodeResult>* episodes = nullptr);
// The same with the traffic behaviour of `traffic` (its density and seed are set per episode).
Result<std::vector<NoCrashRow>> RunNoCrash(std::shared_ptr<const Town> town,
                                           const std::vector<Density>& densities,
                                           const std::string& agent, uint64_t seed, int threads,
                                           const WorldConfig& traffic,
                                           std::vector<EpisodeResult>* episodes = nullptr);

// Seed of one episode of a NoCrash run.
uint64_t EpisodeSeed(uint64_t seed, int route, Density density);

}  // namespace vabs::sim
