// evaluate: the NoCrash episodes of one (policy, town, weathers, density, repetition) cell.
#include <algorithm>
#include <chrono>
#include <filesystem>

#include "jobs/dataset/annotation.h"
#include "jobs/evaluation.h"
#include "jobs/kinds.h"
#include "jobs/sim_camera.h"
#include "shared/rng.h"
#include "sim/expert.h"
#include "sim/nocrash.h"

namespace vabs::jobs {
namespace {

using Clock = std::chrono::steady_clock;

struct Running {
  int index = 0;
  std::unique_ptr<sim::World> world;
  sim::Frame frame;
  std::vector<uint8_t> image;  // what the policy looks at: RGB or reduced labels
  sim::SpeedController speed_control;  // for a policy that predicts a target speed
};

}  // namespace

uint64_t EvalEpisodeSeed(uint64_t eval_seed, int route, int weather, sim::Density density) {
  return sim::EpisodeSeed(DeriveSeed(eval_seed, static_cast<uint64_t>(weather)), route, density);
}

Result<LoadedAgent> LoadAgent(const std::string& policy_path, const std::string& store_root,
                              const std::string& device) {
  LoadedAgent a;
  VABS_ASSIGN_OR_RETURN(a.policy, Policy::Load(policy_path, device));
  const auto& abs = a.policy->abstraction();
  if (abs.kind == "standard" || abs.kind == "hybrid") {
    if (abs.perception_model.empty()) {
      return Status::Corruption(policy_path + ": a " + abs.kind +
                                " policy without its perception model");
    }
    VABS_ASSIGN_OR_RETURN(a.perception,
                          PerceptionModel::LoadForDriving(store_root + "/" + abs.perception_model));
    if (a.perception->width() != a.policy->width() ||
        a.perception->height() != a.policy->height()) {
      return Status::Corruption(policy_path + ": its perception model works at another resolution");
    }
  }
  return a;
}

Result<std::vector<proto::Episode>> RunClosedLoop(Policy& policy, PerceptionModel* perception,
                                                  const std::vector<EvalEpisode>& episodes,
                                                  const EvalOptions& options) {
  const PolicyAbstraction& abs = policy.abstraction();
  // A privileged policy given a perception model drives on its output (cross perception).
  const bool cross = abs.kind == "privileged" && perception != nullptr;
  const bool needs_rgb = abs.kind != "privileged" || cross;
  const bool needs_perception = abs.kind == "standard" || abs.kind == "hybrid" || cross;
  if (needs_perception && perception == nullptr) {
    return Status::InvalidArgument("a " + abs.kind + " policy needs its perception model");
  }
  if (cross && (perception->num_classes() != ClassCount(abs.classes) ||
                perception->width() != policy.width() ||
                perception->height() != policy.height())) {
    return Status::InvalidArgument(
        "the perception model (" + std::to_string(perception->width()) + "×" +
        std::to_string(perception->height()) + ", " + std::to_string(perception->num_classes()) +
        " classes) does not fit the privileged policy (" + std::to_string(policy.width()) + "×" +
        std::to_string(policy.height()) + ", " + std::to_string(ClassCount(abs.classes)) +
        " classes)");
  }
  VABS_ASSIGN_OR_RETURN(auto town, sim::LoadTown(options.town));
  VABS_ASSIGN_OR_RETURN(auto routes, sim::LoadRoutes(*town));
  const sim::StaticScene scene = sim::BuildStaticScene(*town);
  const sim::CameraSpec camera = sim::FrontCamera(policy.width(), policy.height());
  const auto reduction =
      abs.kind == "privileged" ? ClassReduction(abs.classes) : std::array<uint8_t, 256>{};
  sim::Renderer renderer;
  sim::DynamicScene dynamic;

  std::vector<proto::Episode> rows(episodes.size());
  const int max_batch =
      options.max_batch > 0 ? options.max_batch : static_cast<int>(episodes.size());
  int64_t steps_done = 0;
  EvalTimes times;
  for (size_t group = 0; group < episodes.size(); group += max_batch) {
    std::vector<Running> running;
    for (size_t i = group; i < std::min(episodes.size(), group + max_batch); ++i) {
      const auto& e = episodes[i];
      if (e.route < 0 || e.route >= static_cast<int>(routes.size())) {
        return Status::InvalidArgument("route " + std::to_string(e.route) + " is not in 0.." +
                                       std::to_string(routes.size() - 1));
      }
      sim::WorldConfig config;
      config.density = options.density;
      config.seed = e.seed;
      config.reckless_share = options.reckless_share;
      VABS_ASSIGN_OR_RETURN(sim::World world, sim::World::Create(town, config, routes[e.route]));
      Running r;
      r.index = static_cast<int>(i);
      r.world = std::make_unique<sim::World>(std::move(world));
      running.push_back(std::move(r));
    }
    std::vector<Observation> batch;
    std::vector<const uint8_t*> rgb;
    std::vector<std::vector<uint8_t>> predicted;
    std::vector<PolicyControls> controls;
    while (!running.empty()) {
      if (options.context != nullptr && options.context->IsCancelled()) {
        return Status::Cancelled("evaluation cancelled");
      }
      auto lap = Clock::now();
      const auto add_lap = [&](double EvalTimes::*field) {
        const auto now = Clock::now();
        times.*field += std::chrono::duration<double>(now - lap).count();
        lap = now;
      };
      ++times.lockstep_steps;
      // Render every running episode's camera.
      for (auto& r : running) {
        sim::BuildDynamicScene(*r.world, scene, &dynamic);
        sim::RenderOptions ro;
        ro.weather = episodes[r.index].weather;
        ro.seed = r.world->seed();
        ro.step = r.world->step_count();
        ro.rgb = needs_rgb || options.always_rgb;
        VABS_RETURN_IF_ERROR(
            renderer.Render(scene, dynamic, EgoPose2D(*r.world), camera, ro, &r.frame));
        if (abs.kind == "privileged" && !cross) {
          r.image = r.frame.labels;
          ReduceLabels(reduction, &r.image);
        }
      }
      add_lap(&EvalTimes::render_s);
      // Perception, batched.
      if (needs_perception) {
        rgb.clear();
        for (auto& r : running) rgb.push_back(r.frame.rgb.data());
        VABS_RETURN_IF_ERROR(perception->Abstract(rgb, &predicted));
        for (size_t i = 0; i < running.size(); ++i) running[i].image = std::move(predicted[i]);
        add_lap(&EvalTimes::perception_s);
      }
      // The policy, batched.
      batch.clear();
      for (auto& r : running) {
        Observation o;
        o.image = abs.kind == "rgb" ? r.frame.rgb.data() : r.image.data();
        o.speed_mps = static_cast<float>(r.world->ego().speed_mps);
        o.command = static_cast<int>(r.world->command());
        batch.push_back(o);
      }
      VABS_RETURN_IF_ERROR(policy.Act(batch, &controls));
      if (policy.DrivesBySpeedControl()) {
        for (size_t i = 0; i < running.size(); ++i) {
          auto& c = controls[i];
          sim::Controls longitudinal;
          running[i].speed_control.Control(c.target_speed_mps, batch[i].speed_mps,
                                           /*brake_need_mps2=*/0, &longitudinal);
          c.throttle = static_cast<float>(longitudinal.throttle);
          c.brake = static_cast<float>(longitudinal.brake);
        }
      }
      add_lap(&EvalTimes::policy_s);
      // Step the worlds; finished episodes leave the batch.
      for (size_t i = 0; i < running.size(); ++i) {
        auto& r = running[i];
        if (options.on_step) {
          options.on_step({r.index, r.world.get(), &r.frame,
                           abs.kind == "rgb" ? nullptr : r.image.data(), controls[i]});
        }
        r.world->Step({controls[i].steer, controls[i].throttle, controls[i].brake});
        ++steps_done;
      }
      add_lap(&EvalTimes::step_s);
      std::erase_if(running, [&](const Running& r) {
        const sim::World& w = *r.world;
        const bool cut = options.max_steps > 0 && w.step_count() >= options.max_steps;
        if (!w.done() && !cut) return false;
        auto& row = rows[r.index];
        row.set_route(episodes[r.index].route);
        row.set_weather(episodes[r.index].weather);
        row.set_outcome(w.done() ? static_cast<proto::Outcome>(w.outcome()) : proto::TIMEOUT);
        row.set_steps(static_cast<int32_t>(w.step_count()));
        row.set_distance_m(w.distance_m());
        row.set_route_length_m(w.route_length_m());
        row.set_red_lights(w.red_lights());
        row.set_hit_while_stopped(w.done() && w.collision().ego_standing);
        row.set_seed(w.seed());
        row.set_state_hash(w.StateHash());
        return true;
      });
      if (options.context != nullptr && steps_done % 2000 < running.size() + 1) {
        int finished = 0;
        for (const auto& row : rows) finished += row.outcome() != proto::OUTCOME_UNSPECIFIED;
        options.context->Report({finished, static_cast<int64_t>(episodes.size()), 0.0, 0.0});
      }
    }
  }
  if (options.context != nullptr) {
    const auto n = static_cast<int64_t>(episodes.size());
    options.context->Report({n, n, 0.0, 0.0});  // the last word: every episode ended
  }
  if (options.times != nullptr) *options.times = times;
  return rows;
}

Result<proto::JobResult> RunEvaluate(const proto::JobSpec& spec, const JobContext& context) {
  proto::JobResult result = StartResult(spec);
  const auto& p = spec.evaluate();
  VABS_ASSIGN_OR_RETURN(const std::string policy_dir, InputWithFile(spec, context, "policy.ckpt"));
  if (Status s = CheckComputeDevice(context.device); !s.ok()) return s;
  auto agent_or = LoadAgent(policy_dir + "/policy.ckpt", context.store_root,
                            context.device);
  if (!agent_or.ok()) return Deterministic(result, agent_or.status().ToString());
  LoadedAgent agent = std::move(agent_or).value();
  if (!p.perception_variant().empty()) {
    // Cross perception: the privileged policy drives on another variant's perception output.
    if (agent.policy->abstraction().kind != "privileged") {
      return Deterministic(result, "evaluate: perception_variant " + p.perception_variant() +
                                       " is set but the policy is not privileged");
    }
    VABS_ASSIGN_OR_RETURN(const std::string model_dir,
                          InputWithFile(spec, context, "perception.ckpt"));
    auto model_or = PerceptionModel::LoadForDriving(model_dir + "/perception.ckpt");
    if (!model_or.ok()) return Deterministic(result, model_or.status().ToString());
    agent.perception = std::move(model_or).value();
  }
  SetComputeThreads(context.threads);

  const auto density = static_cast<sim::Density>(p.density());
  if (p.routes() <= 0 || p.routes() > sim::kNoCrashRoutes || p.weathers().empty() ||
      !(density == sim::Density::kEmpty || density == sim::Density::kRegular ||
        density == sim::Density::kDense)) {
    return Deterministic(result, "evaluate: routes must be 1..25, weathers and density set");
  }
  std::vector<EvalEpisode> episodes;
  for (int w : p.weathers()) {
    for (int route = 0; route < p.routes(); ++route) {
      episodes.push_back({route, w, EvalEpisodeSeed(spec.seed(), route, w, density)});
    }
  }
  EvalOptions options;
  options.town = p.town();
  options.density = density;
  options.reckless_share = p.reckless_share();
  options.context = &context;
  EvalTimes times;
  options.times = &times;
  auto rows = RunClosedLoop(*agent.policy, agent.perception.get(), episodes, options);
  if (!rows.ok()) {
    if (rows.status().code() == StatusCode::kCancelled) return rows.status();
    return Deterministic(result, "evaluate: " + rows.status().ToString());
  }
  int success = 0;
  int64_t steps = 0;
  for (auto& row : *rows) {
    success += row.outcome() == proto::SUCCESS;
    steps += row.steps();
    *result.add_episodes() = std::move(row);
  }
  auto metric = [&](const char* n, double v) {
    auto* m = result.add_metrics();
    m->set_name(n);
    m->set_value(v);
  };
  metric("episodes", static_cast<double>(episodes.size()));
  metric("success_rate", double(success) / episodes.size());
  metric("steps", static_cast<double>(steps));
  metric("lockstep_steps", static_cast<double>(times.lockstep_steps));
  metric("render_s", times.render_s);
  metric("perception_s", times.perception_s);
  metric("policy_s", times.policy_s);
  metric("step_s", times.step_s);
  result.set_ok(true);
  return result;
}

}  // namespace vabs::jobs
