#include "jobs/perception_frames.h"

#include "jobs/sim_camera.h"
#include "shared/rng.h"
#include "sim/camera.h"
#include "sim/expert.h"
#include "sim/nocrash.h"
#include "sim/scene.h"
#include "sim/weather.h"

namespace vabs::jobs {

std::vector<FrameSetSpec> HeldOutFrameSets(int width, int height, int frames_per_set) {
  FrameSetSpec test{"town02_test", "Town02", {10, 14}, frames_per_set, width, height,
                    HashName("vabs/perception/held_out/town02_test")};
  FrameSetSpec train{"town01_train", "Town01", {1, 3, 6, 8}, frames_per_set, width, height,
                     HashName("vabs/perception/held_out/town01_train")};
  return {test, train};
}

Result<std::vector<Sample>> RenderExpertFrames(const FrameSetSpec& spec) {
  if (spec.weathers.empty() || spec.frames < 0) {
    return Status::InvalidArgument("frame set " + spec.name + ": no weathers or frames < 0");
  }
  for (int w : spec.weathers) VABS_RETURN_IF_ERROR(sim::GetWeather(w).status());
  VABS_ASSIGN_OR_RETURN(std::shared_ptr<const sim::Town> town, sim::LoadTown(spec.town));
  const sim::StaticScene scene = sim::BuildStaticScene(*town);
  // The three cameras in turn (front, left, right), as the control set holds them.
  const sim::CameraSpec cameras[3] = {sim::FrontCamera(spec.width, spec.height),
                                      sim::SideCamera(30.0f, spec.width, spec.height),
                                      sim::SideCamera(-30.0f, spec.width, spec.height)};
  const CameraSlot slots[3] = {CameraSlot::kCentre, CameraSlot::kLeft, CameraSlot::kRight};
  sim::Renderer renderer;
  sim::DynamicScene dynamic;
  sim::Frame frame;
  constexpr int kSkipSteps = 20, kEvery = 20, kMaxSteps = 400;
  std::vector<Sample> out;
  for (uint32_t episode = 0; static_cast<int>(out.size()) < spec.frames; ++episode) {
    if (episode > 10000) return Status::Internal("frame set " + spec.name + ": no episode starts");
    const uint64_t seed = DeriveSeed(spec.seed, episode);
    Rng rng(seed);
    const auto routes = sim::GenerateRoutes(*town, seed);
    if (routes.empty()) return Status::Internal("frame set " + spec.name + ": no routes");
    sim::WorldConfig config;
    config.density = sim::Density::kRegular;
    config.seed = seed;
    // Between NoCrash's regular and dense traffic, as the collect job: plenty of things to see.
    const bool town01 = spec.town == "Town01";
    config.vehicles = static_cast<int>(town01 ? rng.Int(30, 60) : rng.Int(20, 50));
    config.pedestrians = static_cast<int>(rng.Int(50, 100));
    config.time_limit_s = 1e6;
    auto world_or = sim::World::Create(town, config, routes[rng.Below(routes.size())]);
    if (!world_or.ok()) continue;  // no room for this traffic draw
    sim::World world = std::move(world_or).value();
    sim::Expert expert;
    const int weather = spec.weathers[episode % spec.weathers.size()];
    for (int step = 0; step < kMaxSteps && !world.done() &&
                       static_cast<int>(out.size()) < spec.frames;
         ++step) {
      if (step >= kSkipSteps && step % kEvery == 0) {
        sim::BuildDynamicScene(world, scene, &dynamic);
        sim::RenderOptions options;
        options.weather = weather;
        options.seed = seed;
        options.step = step;
        const size_t view = spec.three_cameras ? out.size() % 3 : 0;
        VABS_RETURN_IF_ERROR(
            renderer.Render(scene, dynamic, EgoPose2D(world), cameras[view], options, &frame));
        Sample s = SampleOfFrame(frame);
        s.camera = slots[view];
        s.weather = static_cast<uint8_t>(weather);
        s.episode = episode;
        s.step = static_cast<uint32_t>(step);
        out.push_back(std::move(s));
      }
      world.Step(expert.Act(world));
    }
  }
  return out;
}

}  // namespace vabs::jobs
