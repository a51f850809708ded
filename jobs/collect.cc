// collect: the expert drives, the cameras record (docs/design.md; after CARLA 0.8.4's data
// collector). Control set: Town01 in the train weathers with 30–60 vehicles and 50–100
// pedestrians, noise injected into the executed controls while the clean expert controls are
// the labels, three cameras with the side-camera steering correction, long waits thinned out
// and every failed episode dropped. Perception set: front-camera images with labels and
// boxes from the three cameras, sparse in time so that n images cover many scenes.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <optional>

#include "jobs/dataset/shard.h"
#include "jobs/kinds.h"
#include "jobs/sim_camera.h"
#include "shared/rng.h"
#include "sim/expert.h"
#include "sim/nocrash.h"

namespace vabs::jobs {
namespace {

struct CollectPlan {
  // The first 0.2 s are not recorded (the data collector drops an episode's first frames), but
  // the rest of the start from standstill is: it is the only place the expert drives off with
  // a clear road ahead, and an agent that never saw it stays where NoCrash puts it. (Dropping
  // 0.5 s left 0.7 % of the frames with throttle at standstill.)
  int skip_first_steps = 2;
  int record_every = 3;  // control set: a frame every 0.3 s
  int max_steps = 600;   // an episode lasts at most 60 s (bounds the per-episode buffer)
  bool three_cameras = true;
  // Perception set: each record is one of the three cameras, drawn at random, so that the
  // perception net sees the side views the control set holds, in the same proportions.
  bool one_camera_per_record = false;
  // Waiting (< 0.5 m/s for over 0.5 s: a red light, a queue) is recorded at a tenth of the
  // rate. Recorded at the full rate it was 46 % of a 12,000-frame quick-study set (`vabs
  // dataset stats`), every such frame labelled "no throttle at speed zero", and the policies
  // trained on it stood still at the start of half the routes (the inertia problem of the
  // CILRS paper); at a fifth after 1 s (16 % waiting) they still did on 3 of 8. At a tenth
  // after 0.5 s (collect v4/v5) priv6 agents still timed out on 6–14 of 32 empty Town02
  // episodes (two seeds); at a thirtieth after 0.2 s (v6: 13.2 % of a 24,000-frame set
  // standing, against 17.7 %) on 4 of 32 (docs/experiments.md).
  int standing_after_steps = 2;
  int standing_record_every = 30;  // in records: one of every thirty
  // The waits the control set leaves out, one of every `waits_record_every` records, go to a
  // dataset of their own (control_waits/) that only the target-speed head of a speed-control
  // policy trains on: it learns where the expert's target is 0 (behind a standing car, at a
  // red light) and where it is not (the light turned green, the car ahead drove off) without
  // teaching CILRS to stay put. 0: none.
  int waits_record_every = 0;
  // Longitudinal noise at the start (control set): the ego is held on the brake for 0.5–2 s
  // while the clean expert wants to drive off, and every step of the hold is recorded — the
  // "standing, road clear: go" frames that NoCrash's standing starts need. Without it 0.2 % of
  // the frames stood with throttle (`vabs dataset stats`), and a priv6 agent stood still at
  // the start of 3 of 8 Town02 routes.
  int hold_min_steps = 0, hold_max_steps = 0;
};

CollectPlan PlanFor(bool perception) {
  CollectPlan p;
  if (perception) {
    // A frame every 3 s over at most 40 s: about 13 images an episode, so that 1,600 images
    // come from over a hundred scenes, weathers and traffic draws (at a frame per second, 400
    // images were 10 episodes and the nets learnt those streets).
    p.record_every = 30;
    p.max_steps = 400;
    p.one_camera_per_record = true;
  } else {
    p.hold_min_steps = 5;
    p.hold_max_steps = 20;
    p.waits_record_every = 5;  // with the control set's 1 in 30: 6 of every 30 wait records
  }
  return p;
}

// CARLA 0.8's full steering lock (70°) over ours (sim::Ego::max_wheel_angle_rad, 35°).
constexpr double kCarlaToOurSteer = 70.0 / 35.0;
// The control set's traffic: drawn per episode, uniformly in these ranges.
constexpr int64_t kMinVehicles = 30, kMaxVehicles = 60;
constexpr int64_t kMinPedestrians = 50, kMaxPedestrians = 100;
constexpr double kNoTimeLimitS = 1e6;   // episodes end at max_steps or the goal
constexpr double kStandingMps = 0.5;    // below this the ego counts as standing
constexpr float kSideCameraYawDeg = 30.0f;
constexpr uint32_t kMaxEpisodes = 100000;  // a collection that keeps nothing gives up here

struct Camera {
  sim::CameraSpec spec;
  CameraSlot slot;
  double steer_sign;  // side-camera correction: + for left, − for right
};

std::vector<Camera> CamerasOf(const CollectPlan& plan, int width, int height) {
  std::vector<Camera> cameras = {{sim::FrontCamera(width, height), CameraSlot::kCentre, 0.0}};
  if (plan.three_cameras) {
    cameras.push_back({sim::SideCamera(kSideCameraYawDeg, width, height), CameraSlot::kLeft, +1.0});
    cameras.push_back(
        {sim::SideCamera(-kSideCameraYawDeg, width, height), CameraSlot::kRight, -1.0});
  }
  return cameras;
}

sim::Command RecordedCommand(sim::Command c) {
  return c == sim::Command::kReachGoal ? sim::Command::kFollowLane : c;
}

}  // namespace

double SideCameraSteerCorrection(double speed_mps) {
  const double v_kmh = std::max(0.0, speed_mps) * 3.6;
  // The data collector's correction is in CARLA 0.8's steer units, where full lock is 70° of
  // wheel; our ego's full lock is 35° (sim/world.h), so the same wheel angle is twice the
  // steer value here.
  const double c = 6.0 * std::atan(0.5236 * 6.0 / (v_kmh + 0.05)) / M_PI;
  return kCarlaToOurSteer * std::min(c, 0.3);
}

Sample SampleOfFrame(const sim::Frame& frame) {
  Sample s;
  s.rgb = frame.rgb;
  s.labels = frame.labels;
  for (const auto& b : frame.boxes) {
    s.boxes.push_back({b.class_id, static_cast<uint16_t>(b.x0), static_cast<uint16_t>(b.y0),
                       static_cast<uint16_t>(b.x1), static_cast<uint16_t>(b.y1),
                       b.visible_fraction});
  }
  return s;
}

namespace {

// What a collection renders with, built once.
struct CollectScene {
  std::shared_ptr<const sim::Town> town;
  sim::StaticScene scene;
  std::vector<Camera> cameras;
  sim::Renderer renderer{};
  sim::DynamicScene dynamic{};
  sim::Frame frame{};
};

// One episode to collect: the world of a random route with its traffic drawn, and the draws
// that go with it. Empty when the traffic draw has no room (try another episode).
struct CollectEpisode {
  uint64_t seed = 0;
  std::optional<sim::World> world;
  int weather = 0;
  int hold_steps = 0;
};

Result<CollectEpisode> StartEpisode(const proto::CollectParams& p, const CollectPlan& plan,
                                    std::shared_ptr<const sim::Town> town, uint64_t seed) {
  CollectEpisode e;
  e.seed = seed;
  Rng erng(seed);
  // A random route of the town: start and goal drawn by the route generator.
  const auto routes = sim::GenerateRoutes(*town, seed);
  if (routes.empty()) return Status::NotFound("collect: no route in " + p.town());
  const sim::Route route = routes[erng.Int(0, static_cast<int64_t>(routes.size()) - 1)];
  sim::WorldConfig config;
  config.density = sim::Density::kRegular;
  config.seed = seed;
  config.vehicles = static_cast<int>(erng.Int(kMinVehicles, kMaxVehicles));
  config.pedestrians = static_cast<int>(erng.Int(kMinPedestrians, kMaxPedestrians));
  config.reckless_share = p.reckless_share();
  config.time_limit_s = kNoTimeLimitS;
  auto world_or = sim::World::Create(std::move(town), config, route);
  if (!world_or.ok()) return e;
  e.world.emplace(std::move(world_or).value());
  e.weather = p.weathers(static_cast<int>(erng.Int(0, p.weathers_size() - 1)));
  e.hold_steps = plan.hold_max_steps > 0
                     ? static_cast<int>(erng.Int(plan.hold_min_steps, plan.hold_max_steps))
                     : 0;
  return e;
}

// The sample of camera `cam` at this step: the frame with the clean expert's controls (the
// side cameras' steer corrected) and the measurements.
Sample LabelledSample(const sim::Frame& frame, const sim::World& world, const sim::Expert& expert,
                      const sim::Controls& clean, const Camera& cam, int weather,
                      uint32_t episode, int step) {
  Sample s = SampleOfFrame(frame);
  s.speed_mps = static_cast<float>(world.ego().speed_mps);
  s.command = static_cast<uint8_t>(RecordedCommand(world.command()));
  const double correction = cam.steer_sign * SideCameraSteerCorrection(world.ego().speed_mps);
  s.steer = static_cast<float>(std::clamp(clean.steer + correction, -1.0, 1.0));
  s.throttle = static_cast<float>(clean.throttle);
  s.brake = static_cast<float>(clean.brake);
  s.camera = cam.slot;
  s.weather = static_cast<uint8_t>(weather);
  s.episode = episode;
  s.step = static_cast<uint32_t>(step);
  s.reason = static_cast<uint8_t>(expert.reason());
  s.lead_gap_m = static_cast<float>(expert.lead_gap_m());
  s.target_speed_mps = static_cast<float>(expert.target_speed_mps());
  return s;
}

// Drives episode `e` to its end (the goal, a failure or plan.max_steps) and appends the
// samples it records to `samples`, the waits the control set leaves out to `waits` (when the
// plan keeps them); `steps` counts the steps driven. The waits change nothing else: the
// control set is the same with and without them.
Status DriveEpisode(const proto::CollectParams& p, const CollectPlan& plan, uint32_t episode,
                    CollectEpisode& e, CollectScene& cs, std::vector<Sample>* samples,
                    std::vector<Sample>* waits, int64_t* steps) {
  sim::World& world = *e.world;
  sim::Expert expert;
  sim::NoiseInjector noise(DeriveSeed(e.seed, 1));
  Rng camera_rng(DeriveSeed(e.seed, 2));
  int standing_steps = 0;  // how long the ego has been standing, in steps
  int64_t standing_records = 0;
  for (int step = 0; step < plan.max_steps && !world.done(); ++step) {
    const sim::Controls clean = expert.Act(world);
    const bool holding = step < e.hold_steps;
    standing_steps = world.ego().speed_mps < kStandingMps && !holding ? standing_steps + 1 : 0;
    bool record = step >= plan.skip_first_steps && (holding || step % plan.record_every == 0);
    bool wait_only = false;  // a wait the control set leaves out, for `waits`
    if (record && standing_steps > plan.standing_after_steps) {
      const int64_t r = standing_records++;
      record = r % plan.standing_record_every == 0;
      wait_only = !record && plan.waits_record_every > 0 && r % plan.waits_record_every == 0;
    }
    if (record || wait_only) {
      std::vector<Sample>* out = record ? samples : waits;
      sim::BuildDynamicScene(world, cs.scene, &cs.dynamic);
      const size_t only = plan.one_camera_per_record ? camera_rng.Below(cs.cameras.size()) : 0;
      for (size_t c = 0; c < cs.cameras.size(); ++c) {
        if (plan.one_camera_per_record && c != only) continue;
        sim::RenderOptions options;
        options.weather = e.weather;
        options.seed = e.seed;
        options.step = step;
        VABS_RETURN_IF_ERROR(cs.renderer.Render(cs.scene, cs.dynamic, EgoPose2D(world),
                                                cs.cameras[c].spec, options, &cs.frame));
        out->push_back(LabelledSample(cs.frame, world, expert, clean, cs.cameras[c], e.weather,
                                      episode, step));
      }
    }
    if (holding) {
      world.Step({clean.steer, 0.0, 1.0});
    } else {
      world.Step(p.perception() ? clean : noise.Apply(clean));
    }
    ++*steps;
  }
  return Status::Ok();
}

}  // namespace

Result<proto::JobResult> RunCollect(const proto::JobSpec& spec, const JobContext& context) {
  proto::JobResult result = StartResult(spec);
  const auto& p = spec.collect();
  if (p.frames() <= 0 || p.weathers().empty() || p.image_width() <= 0 || p.image_height() <= 0) {
    return Deterministic(result, "collect: frames, weathers and the image size must be set");
  }
  auto town_or = sim::LoadTown(p.town());
  if (!town_or.ok()) return Deterministic(result, "collect: " + town_or.status().ToString());
  const CollectPlan plan = PlanFor(p.perception());
  CollectScene cs{*town_or, sim::BuildStaticScene(**town_or),
                  CamerasOf(plan, p.image_width(), p.image_height())};

  DatasetFormat format;
  format.width = p.image_width();
  format.height = p.image_height();
  const std::string name = p.perception() ? "perception" : "control";
  DatasetWriter writer(context.output_dir + "/" + name, format);
  std::optional<DatasetWriter> waits_writer;
  if (plan.waits_record_every > 0) {
    waits_writer.emplace(context.output_dir + "/control_waits", format);
  }

  int64_t kept = 0, waits_kept = 0, episodes = 0, dropped_episodes = 0, steps_total = 0;
  std::vector<Sample> episode_samples, episode_waits;
  for (uint32_t episode = 0; kept < p.frames(); ++episode) {
    if (context.IsCancelled()) return Status::Cancelled("collect cancelled");
    if (episode > kMaxEpisodes) {
      return Deterministic(result, "collect: the expert fails every episode");
    }
    auto e = StartEpisode(p, plan, cs.town, DeriveSeed(spec.seed(), episode));
    if (!e.ok()) return Deterministic(result, e.status().message());
    if (!e->world) continue;  // no room for this traffic draw: try another episode
    episode_samples.clear();
    episode_waits.clear();
    VABS_RETURN_IF_ERROR(DriveEpisode(p, plan, episode, *e, cs, &episode_samples,
                                      &episode_waits, &steps_total));
    ++episodes;
    const sim::Outcome outcome = e->world->outcome();
    if (outcome != sim::Outcome::kRunning && outcome != sim::Outcome::kSuccess) {
      ++dropped_episodes;  // a failed episode teaches nothing: drop all of it
      continue;
    }
    // The last episode may be cut short at `frames`: its waits end where its samples do.
    const size_t n = static_cast<size_t>(
        std::min<int64_t>(static_cast<int64_t>(episode_samples.size()), p.frames() - kept));
    const uint32_t last_step =
        n == episode_samples.size() ? UINT32_MAX : n > 0 ? episode_samples[n - 1].step : 0;
    for (size_t i = 0; i < n; ++i) {
      VABS_RETURN_IF_ERROR(writer.Add(std::move(episode_samples[i])));
      ++kept;
    }
    if (waits_writer) {
      for (auto& s : episode_waits) {
        if (s.step > last_step) break;
        VABS_RETURN_IF_ERROR(waits_writer->Add(std::move(s)));
        ++waits_kept;
      }
    }
    context.Report({kept, p.frames(), 0.0, 0.0});
  }
  VABS_RETURN_IF_ERROR(writer.Finish());
  if (waits_writer) VABS_RETURN_IF_ERROR(waits_writer->Finish());

  auto metric = [&](const char* n, double v) {
    auto* m = result.add_metrics();
    m->set_name(n);
    m->set_value(v);
  };
  metric("samples", static_cast<double>(kept));
  if (waits_writer) metric("wait_samples", static_cast<double>(waits_kept));
  metric("episodes", static_cast<double>(episodes));
  metric("dropped_episodes", static_cast<double>(dropped_episodes));
  metric("steps", static_cast<double>(steps_total));
  metric("bytes", static_cast<double>(writer.bytes_written()));
  result.set_ok(true);
  return result;
}

}  // namespace vabs::jobs
