// `vabs sim <episode|nocrash|map|routes|render|video|weathers>`: the simulator's tools.
#include "sim/commands.h"

#include <cstdio>
#include <cmath>
#include <fstream>
#include <string>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "shared/exit_code.h"
#include "shared/subcommands.h"
#include "sim/map_draw.h"
#include "sim/nocrash.h"
#include "sim/render_commands.h"
#include "shared/command_line.h"

namespace vabs::sim {
namespace {

// Seeds are unsigned: CLI11 would read "-1" as 2^64 - 1.
const CLI::Validator kNonNegative(
    [](std::string& text) {
      return text.find('-') == std::string::npos ? std::string()
                                                 : "must be a whole number >= 0, got " + text;
    },
    "UINT >= 0");

int Fail(const Status& s) {
  std::fprintf(stderr, "vabs sim: %s\n", s.ToString().c_str());
  return ExitCodeOf(s);
}

// The `vabs sim episode` command line that replays one NoCrash episode exactly.
std::string ReplayCommand(const EpisodeResult& e, const std::string& agent) {
  return "vabs sim episode --town " + e.town + " --density " + DensityName(e.density) +
         " --route " + std::to_string(e.route) + " --seed " + std::to_string(e.seed) + " --agent " +
         agent;
}

int RunEpisodeCommand(int argc, char** argv) {
  CLI::App app{"Run one NoCrash episode and print a JSON line with its outcome"};
  app.option_defaults()->always_capture_default();
  EpisodeFlags e;
  AddEpisodeFlags(app, e);
  bool json_flag = false;
  int trace_every = 0;
  app.add_option("--trace", trace_every, "print the ego's state to stderr every N steps (0: off)")
      ->check(CLI::Range(0, 100000));
  app.add_flag("--json", json_flag, "(the output is always one JSON line)");
  if (int rc = ParseFlags(app, argc, argv); rc >= 0) return rc;
  const std::string& town_name = e.town;
  const std::string& density_name = e.density;
  const std::string& agent = e.agent;
  const int route_id = e.route;
  const uint64_t seed = e.seed;
  auto town = LoadTown(town_name);
  if (!town.ok()) return Fail(town.status());
  auto density = ParseDensity(density_name);
  if (!density.ok()) return Fail(density.status());
  auto route = LoadRoute(**town, route_id);
  if (!route.ok()) return Fail(route.status());
  auto agent_fn = MakeAgent(agent, seed);
  if (!agent_fn.ok()) return Fail(agent_fn.status());
  AgentFn run_agent = *agent_fn;
  if (trace_every > 0) {
    // Trace lines on stderr: what the ego sees and does.
    run_agent = [inner = *agent_fn, trace_every](const World& w) {
      const Controls c = inner(w);
      if (w.step_count() % trace_every == 0) {
        const Ego& e = w.ego();
        const Lane& lane = w.town().lanes[w.plan().lanes[e.route_index]];
        nlohmann::json j = {{"step", w.step_count()}, {"x", e.pose.position.x}, {"y", e.pose.position.y},
                            {"yaw", e.pose.yaw_rad}, {"speed_mps", e.speed_mps}, {"lane", lane.id},
                            {"lane_s", e.lane_s_m}, {"command", CommandName(w.command())},
                            {"steer", c.steer}, {"throttle", c.throttle}, {"brake", c.brake},
                            {"light", lane.light_head >= 0 ? static_cast<int>(w.light_state(lane.light_head)) : -1},
                            {"remaining_m", w.route_remaining_m()}};
        std::fprintf(stderr, "%s\n", j.dump().c_str());
      }
      return c;
    };
  }
  auto r = RunEpisode(*town, *route, *density, seed, run_agent);
  if (!r.ok()) return Fail(r.status());
  nlohmann::json j;
  j["town"] = r->town;
  j["route"] = r->route;
  j["density"] = DensityName(r->density);
  j["seed"] = r->seed;
  j["agent"] = agent;
  j["outcome"] = OutcomeName(r->outcome);
  j["steps"] = r->steps;
  j["distance_m"] = std::round(r->distance_m * 100) / 100;
  j["route_length_m"] = std::round(r->route_length_m * 100) / 100;
  j["red_lights"] = r->red_lights;
  j["hit_while_stopped"] = r->hit_while_stopped;
  j["state_hash"] = r->state_hash;
  std::printf("%s\n", j.dump().c_str());
  return 0;
}

int RunNoCrashCommand(int argc, char** argv) {
  CLI::App app{"Run the NoCrash benchmark: all routes x densities, success / collision / timeout per density"};
  app.option_defaults()->always_capture_default();
  std::string town_name = "Town02", agent = "expert";
  std::vector<std::string> density_names = {"empty", "regular", "dense"};
  uint64_t seed = 0;
  int threads = 2;
  bool json = false, episodes = false;
  app.add_option("--town", town_name, "Town01 or Town02");
  app.add_option("--agent", agent, "expert, expert_noisy or straight");
  app.add_option("--densities", density_names, "densities to run");
  app.add_option("--seed", seed,
                 "base seed; episode seeds derive from it, the route and the density")
      ->check(kNonNegative);
  app.add_option("--threads", threads, "episodes in parallel (results do not depend on it)")
      ->check(CLI::Range(1, 256));
  app.add_flag("--json", json, "one JSON line per density");
  app.add_flag("--episodes", episodes,
               "also print one JSON line per episode, with its seed and the `vabs sim episode` "
               "command that replays it");
  if (int rc = ParseFlags(app, argc, argv); rc >= 0) return rc;
  auto town = LoadTown(town_name);
  if (!town.ok()) return Fail(town.status());
  std::vector<Density> densities;
  for (const auto& n : density_names) {
    auto d = ParseDensity(n);
    if (!d.ok()) return Fail(d.status());
    densities.push_back(*d);
  }
  std::vector<EpisodeResult> eps;
  auto rows = RunNoCrash(*town, densities, agent, seed, threads, &eps);
  if (!rows.ok()) return Fail(rows.status());
  if (episodes) {
    for (const auto& e : eps) {
      nlohmann::json j = {{"town", e.town},
                          {"route", e.route},
                          {"density", DensityName(e.density)},
                          {"seed", e.seed},
                          {"outcome", OutcomeName(e.outcome)},
                          {"steps", e.steps},
                          {"distance_m", std::round(e.distance_m * 10) / 10},
                          {"red_lights", e.red_lights},
                          {"hit_while_stopped", e.hit_while_stopped},
                          {"state_hash", e.state_hash},
                          {"replay", ReplayCommand(e, agent)}};
      std::printf("%s\n", j.dump().c_str());
    }
  }
  if (json) {
    for (const NoCrashRow& r : *rows) {
      nlohmann::json j = {{"town", town_name},
                          {"agent", agent},
                          {"density", DensityName(r.density)},
                          {"episodes", r.episodes},
                          {"success_rate", r.success_rate()},
                          {"collision_rate", r.collision_rate()},
                          {"timeout_rate", r.timeout_rate()},
                          {"collision_vehicle", r.collision_vehicle},
                          {"collision_pedestrian", r.collision_pedestrian},
                          {"collision_static", r.collision_static},
                          {"hit_while_stopped", r.hit_while_stopped},
                          {"red_lights", r.red_lights}};
      std::printf("%s\n", j.dump().c_str());
    }
    return 0;
  }
  std::printf("NoCrash %s, agent %s, seed %llu\n", town_name.c_str(), agent.c_str(),
              static_cast<unsigned long long>(seed));
  std::printf("%-8s %9s %9s %9s   %-28s %12s %10s\n", "density", "success", "collision", "timeout",
              "collisions (veh/ped/static)", "hit stopped", "red lights");
  for (const NoCrashRow& r : *rows)
    std::printf("%-8s %8.0f%% %8.0f%% %8.0f%%   %-28s %12d %10d\n", DensityName(r.density), 100 * r.success_rate(),
                100 * r.collision_rate(), 100 * r.timeout_rate(),
                (std::to_string(r.collision_vehicle) + "/" + std::to_string(r.collision_pedestrian) + "/" +
                 std::to_string(r.collision_static) + " of " + std::to_string(r.episodes))
                    .c_str(),
                r.hit_while_stopped, r.red_lights);
  return 0;
}

int RunMapCommand(int argc, char** argv) {
  CLI::App app{"Draw a top-down picture of a town with its routes, lights and a traffic snapshot"};
  app.option_defaults()->always_capture_default();
  EpisodeFlags e;
  std::string out;
  int steps = 100;
  double px_per_m = 2.0;
  AddEpisodeFlags(app, e, /*with_agent=*/false);
  app.add_option("--out", out, "image file (.png)")->required();
  app.add_option("--steps", steps, "steps to run (expert on --route) before the snapshot")
      ->check(CLI::Range(0, 100000));
  app.add_option("--px-per-m", px_per_m, "scale: pixels per metre")->check(CLI::Range(0.25, 10.0));
  if (int rc = ParseFlags(app, argc, argv); rc >= 0) return rc;
  const std::string& town_name = e.town;
  const std::string& density_name = e.density;
  const uint64_t seed = e.seed;
  auto town = LoadTown(town_name);
  if (!town.ok()) return Fail(town.status());
  auto density = ParseDensity(density_name);
  if (!density.ok()) return Fail(density.status());
  auto routes = LoadRoutes(**town);
  if (!routes.ok()) return Fail(routes.status());
  auto route = LoadRoute(**town, e.route);
  if (!route.ok()) return Fail(route.status());
  auto world = World::Create(*town, *density, seed, *route);
  if (!world.ok()) return Fail(world.status());
  auto agent = MakeAgent("expert", seed);
  for (int i = 0; i < steps && !world->done(); ++i) world->Step((*agent)(*world));
  const Status s = DrawMap(**town, *routes, &*world, out, px_per_m);
  if (!s.ok()) return Fail(s);
  std::printf("{\"town\":\"%s\",\"out\":\"%s\",\"routes\":%zu,\"lights\":%zu,\"objects\":%zu}\n", town_name.c_str(),
              out.c_str(), routes->size(), (*town)->light_heads.size(), (*town)->objects.size());
  return 0;
}

int RunRoutesCommand(int argc, char** argv) {
  CLI::App app{"Generate the NoCrash routes of both towns (what sim/data/routes.json stores)"};
  uint64_t seed = kRouteSeed;
  std::string out;
  app.option_defaults()->always_capture_default();
  app.add_option("--seed", seed, "generator seed (the stored routes use 2020)")
      ->check(kNonNegative);
  app.add_option("--out", out, "write here instead of stdout");
  if (int rc = ParseFlags(app, argc, argv); rc >= 0) return rc;
  std::vector<std::shared_ptr<const Town>> towns;
  std::vector<std::pair<const Town*, std::vector<Route>>> all;
  for (const auto& name : TownNames()) {
    auto town = LoadTown(name);
    if (!town.ok()) return Fail(town.status());
    towns.push_back(*town);
    all.push_back({towns.back().get(), GenerateRoutes(**town, seed)});
  }
  const std::string text = RoutesJson(all);
  if (out.empty()) {
    std::fputs(text.c_str(), stdout);
    return 0;
  }
  std::ofstream f(out);
  f << text;
  if (!f) return Fail(Status::Unavailable("could not write " + out));
  return 0;
}

void PrintUsage(FILE* out) {
  std::fprintf(out,
               "usage: vabs sim <command> [options]\n\n"
               "  episode   run one NoCrash episode, print a JSON line\n"
               "  nocrash   run all routes x densities, print the success/collision/timeout table\n"
               "  map       draw a top-down picture of a town\n"
               "  routes    generate the NoCrash routes (sim/data/routes.json)\n"
               "  render    render camera frames (renderer)\n"
               "  video     render an episode video (renderer)\n"
               "  weathers  measure every weather's road, lane-marking and sidewalk contrast\n");
}

constexpr Subcommand kCommands[] = {
    {"episode", RunEpisodeCommand, "run one NoCrash episode, print a JSON line"},
    {"nocrash", RunNoCrashCommand, "run all routes x densities, print the table"},
    {"map", RunMapCommand, "draw a top-down picture of a town"},
    {"routes", RunRoutesCommand, "generate the NoCrash routes (sim/data/routes.json)"},
    {"render", RunSimRenderCommand, "render camera frames (renderer)"},
    {"video", RunSimVideoCommand, "render an episode video (renderer)"},
    {"weathers", RunSimWeathersCommand, "measure every weather's contrast"},
};

}  // namespace

int ParseFlags(CLI::App& app, int argc, char** argv) {
  if (int rc = ParseCommandLine(app, argc, argv); rc >= 0) return rc;
  return -1;
}

void AddEpisodeFlags(CLI::App& app, EpisodeFlags& flags, bool with_agent) {
  app.add_option("--town", flags.town, "Town01 or Town02");
  app.add_option("--density", flags.density, "empty, regular or dense");
  app.add_option("--route", flags.route, "NoCrash route index")
      ->check(CLI::Range(0, kNoCrashRoutes - 1));
  app.add_option("--seed", flags.seed, "episode seed (traffic, lights, noise)")
      ->check(kNonNegative);
  if (with_agent) app.add_option("--agent", flags.agent, "expert, expert_noisy or straight");
}

int RunSimCommand(int argc, char** argv) {
  const SubcommandChoice choice = ChooseSubcommand(kCommands, argc, argv);
  if (choice.missing || choice.help) {
    PrintUsage(choice.help ? stdout : stderr);
    return choice.help ? 0 : 2;
  }
  if (choice.command == nullptr) {
    std::fprintf(stderr, "vabs sim: unknown command \"%s\"\n\n", choice.unknown.c_str());
    PrintUsage(stderr);
    return 2;
  }
  // No exception (OpenCV's, say) may escape a command: say what failed instead of aborting.
  try {
    return RunSubcommand(*choice.command, "vabs sim", argc, argv);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "vabs sim %s: internal error: %s\n", choice.command->name, e.what());
    return 1;
  }
}

}  // namespace vabs::sim
