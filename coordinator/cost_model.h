// What a job costs, in CPU seconds on one worker thread, before it runs: a unit of
// work per kind (collected frame, training sample, evaluated episode step) times a rate. The
// scheduler ranks ready jobs by it (coordinator/scheduler.h) and `vabs plan` sizes a study
// with it. Static rates are estimates from the measurements in docs/benchmarks.md until a study
// file gives measured ones (MeasuredRates).
#pragma once

#include <map>
#include <string>
#include <vector>

#include "shared/proto/job.pb.h"
#include "shared/status.h"

namespace vabs::results {
class Db;
}

namespace vabs::coordinator {

// A job's work in the unit its kind is paid in.
struct JobWork {
  std::string kind;  // "collect", "train_policy", ... (shared/job_kinds names)
  std::string unit;  // "frame", "sample", "episode step", "job", "hash"
  double units = 0.0;
};

// What a job's cost depends on beyond its own spec: the data it reads (found in the plan).
struct WorkInput {
  double frames = 0;         // abstract: the frames of the control set it labels
  int width = 100, height = 44;  // the image size of the collected data the job reads
  std::string backbone = "resnet_small";  // evaluate: the policy's
};

// The relative cost of one CILRS sample (training) or step (inference): the pixels against
// 100x44 times the backbone's cost against resnet_small (resnet18 23, resnet34 46: the ResNet-18
// at 200x88 measured 0.158 s per sample on one loaded core, against 0.0017 s for resnet_small
// at 100x44 with `vabs bench train`; ResNet-34 has twice ResNet-18's FLOPs).
double PolicyCostFactor(const std::string& backbone, int width, int height);

// The unit and amount of work of a job spec. Work is counted in units of the cheapest
// configuration the static rates were measured on (resnet_small at 100x44): a sample of a
// larger image or backbone counts PolicyCostFactor of them, so one rate serves every study and
// a rate measured on one configuration transfers to another. Evaluation steps are the expert's
// mean NoCrash episode length per density (Town02: 865 / 1,020 / 1,922 steps,
// docs/benchmarks.md).
JobWork WorkOf(const proto::JobSpec& spec, const WorkInput& input = {});

// WorkOf for every job of a plan (inputs before dependents), resolving abstract jobs' frames
// from their collect input.
std::vector<JobWork> WorkOfPlan(const std::vector<proto::JobSpec>& jobs);

// Seconds per unit of one kind and where the figure comes from.
struct Rate {
  double seconds_per_unit = 0.0;
  std::string source;  // "estimate: ..." or "measured: N jobs in <db>"
  bool measured = false;
};

// The static rate of `kind` (every kind has one; test kinds too).
Rate StaticRate(const std::string& kind);

// Estimated seconds of a job's work with the static rates.
double EstimateSeconds(const JobWork& work);

// Rates measured in a study file: per kind, the sum of wall_s over the sum of units of its
// done jobs that ran (not imported). Kinds without such jobs are absent. `configurations`, when
// given, receives the policy configurations the file trained ("resnet_small 100x44").
Result<std::map<std::string, Rate>> MeasuredRates(results::Db& db,
                                                  std::vector<std::string>* configurations = nullptr);

// The policy configurations ("resnet18 200x88") a plan trains, in plan order, each once.
std::vector<std::string> PolicyConfigurations(const std::vector<proto::JobSpec>& jobs);

// How much faster one job runs with `threads` torch threads than with one: 1.43 at 2 (`vabs
// bench train`, 832 against 580 samples/s), then the square root of the threads.
double ThreadSpeedup(int threads);

}  // namespace vabs::coordinator
