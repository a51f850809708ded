// sim_fairness_report: the expert's NoCrash table with what a fair evaluation must see apart —
// success, each collision kind, timeouts, collisions while the ego stood still, red lights the
// ego ran — and the overlaps between actors that the world should never show (a pedestrian's
// centre inside a traffic car; two traffic cars' boxes overlapping). Uses only the World's
// public API, so the same file measures the simulator before and after a change.
//
//   build/tests/sim/sim_fairness_report --town Town02 --seeds 6 [--json]
//
// Episode seeds are EpisodeSeed(base, route, density) for base seeds 0..seeds-1 (base 0 is
// what `vabs sim nocrash` runs).
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "sim/nocrash.h"

namespace vabs::sim {
namespace {

struct Row {
  int episodes = 0, success = 0, timeout = 0;
  int vehicle = 0, pedestrian = 0, static_hit = 0;
  int hit_while_stopped = 0;  // collisions after the ego stood (< 0.1 m/s) for >= 1 s
  int red_lights = 0, red_light_episodes = 0;
  long ped_in_car_steps = 0;  // (pedestrian, car, step) triples with the centre inside the box
  long car_car_steps = 0;     // (car, car, step) triples with overlapping boxes
  long car_car_events = 0;    // overlaps that begin (the pair did not overlap the step before)
};

Box2 BoxOf(const Vehicle& v) {
  return {v.pose.position, v.pose.yaw_rad, v.length_m / 2, v.width_m / 2};
}

// Pairs further apart than this (squared metres) cannot overlap: two cars, a car and a person.
constexpr double kCarPairCheckSq = 36.0;
constexpr double kPedestrianCheckSq = 9.0;
// The ego stood this many steps (1 s) before a collision: it was hit while stopped.
constexpr int kStoppedSteps = 10;

// One step's overlaps: car-car pairs (and the overlaps that begin now, against `prev`) and
// pedestrians inside a car's box.
void CountOverlaps(const World& world, std::vector<uint8_t>& prev, Row* row) {
  const auto& vs = world.vehicles();
  const size_t n = vs.size();
  for (size_t i = 0; i < n; ++i) {
    const Box2 bi = BoxOf(vs[i]);
    for (size_t j = i + 1; j < n; ++j) {
      if ((vs[i].pose.position - vs[j].pose.position).SquaredNorm() > kCarPairCheckSq) {
        prev[i * n + j] = 0;
        continue;
      }
      const bool o = BoxesOverlap(bi, BoxOf(vs[j]));
      if (o) {
        ++row->car_car_steps;
        if (!prev[i * n + j]) ++row->car_car_events;
      }
      prev[i * n + j] = o;
    }
    for (const Pedestrian& p : world.pedestrians()) {
      if ((p.pose.position - vs[i].pose.position).SquaredNorm() < kPedestrianCheckSq &&
          PointInBox(p.pose.position, bi)) {
        ++row->ped_in_car_steps;
      }
    }
  }
}

// The expert drives one episode; its outcome and overlaps go into `row`.
Status RunEpisode(const std::shared_ptr<const Town>& town, const Route& route, Density d,
                  uint64_t seed, Row* row) {
  VABS_ASSIGN_OR_RETURN(auto world, World::Create(town, d, seed, route));
  auto agent = MakeAgent("expert", seed);
  const size_t n = world.vehicles().size();
  std::vector<uint8_t> prev_overlap(n * n, 0);
  int stopped_steps = 0;
  while (!world.done()) {
    stopped_steps = world.ego().speed_mps < 0.1 ? stopped_steps + 1 : 0;
    world.Step((*agent)(world));
    CountOverlaps(world, prev_overlap, row);
  }
  ++row->episodes;
  switch (world.outcome()) {
    case Outcome::kSuccess:
      ++row->success;
      break;
    case Outcome::kTimeout:
      ++row->timeout;
      break;
    case Outcome::kCollisionVehicle:
      ++row->vehicle;
      break;
    case Outcome::kCollisionPedestrian:
      ++row->pedestrian;
      break;
    case Outcome::kCollisionStatic:
      ++row->static_hit;
      break;
    case Outcome::kRunning:
      break;
  }
  const bool collided = world.outcome() == Outcome::kCollisionVehicle ||
                        world.outcome() == Outcome::kCollisionPedestrian ||
                        world.outcome() == Outcome::kCollisionStatic;
  if (collided && stopped_steps >= kStoppedSteps) ++row->hit_while_stopped;
  row->red_lights += world.red_lights();
  row->red_light_episodes += world.red_lights() > 0;
  return Status::Ok();
}

void PrintRow(const std::string& town, Density d, int seeds, const Row& row, bool json) {
  if (json) {
    std::printf(
        "{\"town\":\"%s\",\"density\":\"%s\",\"seeds\":%d,\"episodes\":%d,\"success\":%d,"
        "\"success_rate\":%.4f,\"collision_vehicle\":%d,\"collision_pedestrian\":%d,"
        "\"collision_static\":%d,\"timeout\":%d,\"hit_while_stopped\":%d,\"red_lights\":%d,"
        "\"red_light_episodes\":%d,\"ped_in_car_steps\":%ld,\"car_car_steps\":%ld,"
        "\"car_car_overlaps\":%ld}\n",
        town.c_str(), DensityName(d), seeds, row.episodes, row.success,
        double(row.success) / row.episodes, row.vehicle, row.pedestrian, row.static_hit,
        row.timeout, row.hit_while_stopped, row.red_lights, row.red_light_episodes,
        row.ped_in_car_steps, row.car_car_steps, row.car_car_events);
    return;
  }
  if (d == Density::kEmpty) {
    std::printf("%-7s %-8s %5s %8s %4s %4s %4s %8s %8s %7s %10s %9s %8s\n", "town", "density",
                "eps", "success", "veh", "ped", "sta", "timeout", "hit_stop", "red_run",
                "ped_in_car", "car_car", "car_car_n");
  }
  std::printf("%-7s %-8s %5d %7.1f%% %4d %4d %4d %8d %8d %7d %10ld %9ld %8ld\n", town.c_str(),
              DensityName(d), row.episodes, 100.0 * row.success / row.episodes, row.vehicle,
              row.pedestrian, row.static_hit, row.timeout, row.hit_while_stopped, row.red_lights,
              row.ped_in_car_steps, row.car_car_steps, row.car_car_events);
}

int Main(int argc, char** argv) {
  std::string town_name = "Town02";
  int seeds = 1;
  bool json = false;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--town" && i + 1 < argc) {
      town_name = argv[++i];
    } else if (a == "--seeds" && i + 1 < argc) {
      seeds = std::atoi(argv[++i]);
    } else if (a == "--json") {
      json = true;
    } else {
      std::fprintf(stderr,
                   "usage: sim_fairness_report [--town Town01|Town02] [--seeds N] [--json]\n");
      return 2;
    }
  }
  if (seeds < 1 || seeds > 100) {
    std::fprintf(stderr, "sim_fairness_report: --seeds %d is out of range; use 1..100\n", seeds);
    return 2;
  }
  auto town = LoadTown(town_name);
  if (!town.ok()) {
    std::fprintf(stderr, "sim_fairness_report: %s\n", town.status().ToString().c_str());
    return 2;
  }
  auto routes = LoadRoutes(**town);
  if (!routes.ok()) return 1;
  for (Density d : {Density::kEmpty, Density::kRegular, Density::kDense}) {
    Row row;
    for (int base = 0; base < seeds; ++base) {
      for (const Route& route : *routes) {
        const uint64_t seed = EpisodeSeed(static_cast<uint64_t>(base), route.id, d);
        if (Status s = RunEpisode(*town, route, d, seed, &row); !s.ok()) {
          std::fprintf(stderr, "sim_fairness_report: %s\n", s.ToString().c_str());
          return 1;
        }
      }
    }
    PrintRow(town_name, d, seeds, row, json);
  }
  return 0;
}

}  // namespace
}  // namespace vabs::sim

int main(int argc, char** argv) { return vabs::sim::Main(argc, argv); }
