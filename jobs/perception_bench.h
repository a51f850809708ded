// `vabs bench perception`'s measurement (torch-free interface; the flags live in bench/):
// training and inference throughput of the default perception network on the real code paths
// (PerceptionTrainer::Step, PerceptionModel::Abstract).
#pragma once

#include <string>

#include "jobs/models/perception_trainer.h"

#include "shared/status.h"

namespace vabs::jobs {

struct PerceptionBenchOptions {
  std::string kind = "standard";  // "standard" (SIX) | "hybrid"
  int width = 200, height = 88;
  int threads = 1;
  int train_batch = 16;
  int infer_batch = 64;
  double seconds = 3;  // per measurement, after a warm-up
};

struct PerceptionBenchRow {
  int threads = 1;
  double train_images_per_s = 0;
  double infer_images_per_s_batched = 0;
  double infer_images_per_s_single = 0;
  double gflop_per_image = 0;   // forward, counted from the layers
  double gflops_per_s = 0;      // batched inference: gflop_per_image × images/s
  double train_gflops_per_s = 0;  // ≈ 3 × forward FLOPs per trained image
  // Where the timed training steps' time went, and how many images they trained.
  PerceptionStepPhases train_phases;
  int64_t train_images = 0;
};

// InvalidArgument on bad options.
Result<PerceptionBenchRow> BenchPerception(const PerceptionBenchOptions& options);

}  // namespace vabs::jobs
