// Camera frames rendered on the fly with the expert driving, for what a perception model is
// measured on (held-out towns, weathers and seeds the collect job never saw) and for the tools
// that show it. Torch-free.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "jobs/dataset/shard.h"
#include "shared/status.h"

namespace vabs::jobs {

struct FrameSetSpec {
  std::string name;            // metric prefix: "town02_test", "town01_train"
  std::string town;            // "Town01" | "Town02"
  std::vector<int> weathers;   // episode e uses weathers[e % size]
  int frames = 200;
  int width = 200, height = 88;
  uint64_t seed = 0;           // episode e: DeriveSeed(seed, e)
  bool three_cameras = true;   // frame k from camera k % 3 (front, left, right); else front
};

// The held-out sets of train_perception: Town02 in the test weathers 10 and 14, and Town01 in
// the train weathers 1, 3, 6, 8, on fixed seeds of their own (not the collect job's, which
// derive from the study seed), so every perception model of every study meets the same images.
std::vector<FrameSetSpec> HeldOutFrameSets(int width, int height, int frames_per_set);

// Camera frames (RGB, 14-class labels, boxes; the three cameras in turn) every 20th step after the first 20 of
// expert-driven episodes in regular-to-dense traffic, until `spec.frames` are collected.
// InvalidArgument naming a bad town or weather.
Result<std::vector<Sample>> RenderExpertFrames(const FrameSetSpec& spec);

}  // namespace vabs::jobs
