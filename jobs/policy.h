// A trained driving policy (CILRS) behind a torch-free interface, for the evaluate job and
// `vabs drive`: what it looks at (its abstraction) and, for a batch of observations, the
// controls it applies (CILRS's test-time brake rule included).
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "shared/proto/common.pb.h"
#include "shared/status.h"

namespace vabs::jobs {

// How the policy sees the world.
struct PolicyAbstraction {
  std::string kind = "rgb";  // "rgb" | "privileged" | "standard" | "hybrid"
  proto::ClassSet classes = proto::CLASS_SET_UNSPECIFIED;  // privileged / standard; hybrid: SIX
  // Standard / hybrid: the perception model, relative to the store root ("<key>/perception.ckpt").
  std::string perception_model;
  int channels() const;  // 3 for RGB, else the class count K
};

// Writes the network input of one image, channels last: [H][W][C] floats. RGB: value/255 − 0.5;
// otherwise one-hot of the reduced label ids (kOutsideClassSet → all zeros).
void FillPolicyInput(const PolicyAbstraction& a, const uint8_t* image, int width, int height,
                     float* out_hwc);

struct Observation {
  const uint8_t* image = nullptr;  // RGB [H][W][3] or reduced labels [H][W], per abstraction
  float speed_mps = 0;
  int command = 2;  // CARLA code
};

struct PolicyControls {
  float steer = 0, throttle = 0, brake = 0;
  // ≥ 0: the target speed (m/s) of a policy that drives through a speed controller
  // (DrivesBySpeedControl below), 0 where it is below the policy's stop threshold; its
  // throttle and brake are then the controller's to set.
  float target_speed_mps = -1;
};

class Policy {
 public:
  virtual ~Policy() = default;
  // Loads `policy.ckpt` (weights only are used) onto `device` ("cpu", "cuda:0", …; checked
  // by the caller with CheckComputeDevice). NotFound / Corruption naming the path.
  static Result<std::unique_ptr<Policy>> Load(const std::string& path,
                                              const std::string& device = "cpu");

  virtual const PolicyAbstraction& abstraction() const = 0;
  virtual int width() const = 0;
  virtual int height() const = 0;
  // True when the policy predicts a target speed for the speed controller (the study's
  // policy.speed_control) instead of driving with its own throttle and brake.
  virtual bool DrivesBySpeedControl() const = 0;
  // One batched forward pass (eval mode). Controls are rounded to 1/1000 (the actuators'
  // resolution), so that float noise of different batch shapes does not change an episode.
  virtual Status Act(const std::vector<Observation>& batch, std::vector<PolicyControls>* out) = 0;
};

}  // namespace vabs::jobs
