// Rendering the ego's cameras from a World, for the jobs that collect data and evaluate
// agents. Internal to jobs/; no torch.
#pragma once

#include <memory>

#include "jobs/dataset/shard.h"
#include "sim/camera.h"
#include "sim/scene.h"
#include "sim/world.h"

namespace vabs::jobs {

inline sim::Pose2D EgoPose2D(const sim::World& world) {
  const auto& p = world.ego().pose;
  return {static_cast<float>(p.position.x), static_cast<float>(p.position.y),
          static_cast<float>(p.yaw_rad)};
}

// CILRS's steering correction for a side camera turned by ±30°, in steer units at the ego's
// speed: 6·atan(0.5236·6 / (v_kmh + 0.05)) / π, capped at ±0.3. Positive: the left camera
// (which sees the road as if the car had turned left) is labelled with more right steer.
double SideCameraSteerCorrection(double speed_mps);

// A dataset sample holding a rendered frame's RGB, labels and boxes; the caller fills in the
// measurements, controls and where the frame came from.
Sample SampleOfFrame(const sim::Frame& frame);

}  // namespace vabs::jobs
