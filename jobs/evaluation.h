// Closed-loop NoCrash evaluation of a policy (docs/design.md): many episodes stepped in lockstep so
// that the perception network and the policy run batched across every episode still driving.
// Torch-free interface; used by the evaluate job, `vabs drive` and `vabs bench eval`.
#pragma once

#include <functional>
#include <string>
#include <vector>

#include "jobs/job.h"
#include "jobs/models/perception.h"
#include "jobs/policy.h"
#include "sim/camera.h"
#include "sim/world.h"

namespace vabs::jobs {

struct EvalEpisode {
  int route = 0;
  int weather = 10;
  uint64_t seed = 0;
};

// One step of one episode, as the policy saw it (for videos).
struct StepView {
  int episode = 0;  // index into the episodes passed in
  const sim::World* world = nullptr;
  const sim::Frame* frame = nullptr;       // the rendered camera (RGB when rendered)
  const uint8_t* abstraction = nullptr;    // reduced labels [H][W], or nullptr for RGB policies
  PolicyControls controls;
};

// Where an evaluation's time went (seconds of this thread's wall clock), and how many lockstep
// steps its batches took: each one a perception and a policy forward pass whatever the batch.
struct EvalTimes {
  double render_s = 0, perception_s = 0, policy_s = 0, step_s = 0;
  int64_t lockstep_steps = 0;
};

struct EvalOptions {
  std::string town = "Town02";
  sim::Density density = sim::Density::kEmpty;
  double reckless_share = 0;  // traffic drivers who run red lights (sim::WorldConfig)
  // Episodes stepped together; 0 = all of them. 1 runs them one after another.
  int max_batch = 0;
  // > 0 ends every episode after this many steps as a timeout (tests and tools only; the
  // NoCrash time limit applies otherwise).
  int max_steps = 0;
  std::function<void(const StepView&)> on_step;  // may be empty
  // Render RGB even where the policy does not look at it (a privileged policy's video).
  bool always_rgb = false;
  const JobContext* context = nullptr;           // cancel flag and progress; may be null
  EvalTimes* times = nullptr;                    // filled in when given
};

// The episode seed of (evaluation seed, route, weather): the same for every variant.
uint64_t EvalEpisodeSeed(uint64_t eval_seed, int route, int weather, sim::Density density);

// Runs the episodes to their ends. `perception` is required for standard / hybrid policies;
// given to a privileged policy, it drives on the perception's output (cross perception).
// Episode rows carry the NoCrash outcome, steps, distances, red lights, seed and state hash.
Result<std::vector<proto::Episode>> RunClosedLoop(Policy& policy, PerceptionModel* perception,
                                                  const std::vector<EvalEpisode>& episodes,
                                                  const EvalOptions& options);

// Loads a policy and, when it needs one, its perception model (path relative to store_root).
struct LoadedAgent {
  std::unique_ptr<Policy> policy;
  std::unique_ptr<PerceptionModel> perception;
};
// The policy runs on `device` (the worker's --device); the perception model on the CPU.
Result<LoadedAgent> LoadAgent(const std::string& policy_path, const std::string& store_root,
                              const std::string& device = "cpu");

}  // namespace vabs::jobs
