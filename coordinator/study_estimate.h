// `vabs plan`: what a study will cost before it is submitted — the jobs of each
// kind and their CPU hours, from per-kind rates (coordinator/cost_model.h): measured in a
// finished study file when one is given, else the static estimates, each marked as such.
#pragma once

#include <cstdint>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "coordinator/cost_model.h"
#include "shared/proto/study.pb.h"

namespace vabs::coordinator {

struct KindEstimate {
  std::string kind;
  int64_t jobs = 0;
  std::string unit;
  double units = 0.0;
  Rate rate;
  double cpu_hours = 0.0;
  // With adaptive seeds: the jobs and hours if every variant grows to seeds.max.
  int64_t jobs_at_max_seeds = 0;
  double cpu_hours_at_max_seeds = 0.0;
};

// The makespan of the plan on `workers` one-thread workers by list scheduling with the same
// rates: each free worker takes the ready job with the longest remaining path (as the
// coordinator does), or, for comparison, the first in plan order (FIFO).
struct ScheduleEstimate {
  int workers = 0;
  double critical_path_h = 0.0, lower_bound_h = 0.0;  // bound = max(total / workers, path)
  double makespan_h = 0.0;       // critical-path order
  double fifo_makespan_h = 0.0;  // plan order
};

struct PlanEstimate {
  std::string study;
  bool synthetic = false;  // the spec runs test kinds; the estimate is for the real ones
  bool adaptive_seeds = false;
  std::vector<KindEstimate> kinds;  // in DAG order
  int64_t jobs = 0, jobs_at_max_seeds = 0;
  double cpu_hours = 0.0, cpu_hours_at_max_seeds = 0.0;
  std::optional<ScheduleEstimate> schedule;  // with workers > 0
  int threads = 1;                           // torch threads of each worker
  std::vector<std::string> configurations;   // the policy configurations it trains
  std::vector<std::string> warnings;         // e.g. rates measured on another configuration
  // Training the policies on one GPU, assuming kAssumedGpuFlops sustained (no GPU here to
  // measure one): an estimate, said as one.
  double gpu_days_policy_training = 0.0;
};

// The GPU the estimate assumes: 10 TFLOP/s of fp32 sustained on a CILRS training step.
inline constexpr double kAssumedGpuFlops = 10e12;
// One resnet_small sample at 100x44, forward and backward: 77.8 GFLOP/s at 580 samples/s
// (`vabs bench train`, one thread).
inline constexpr double kFlopsPerSmallSample = 0.134e9;

// Estimates the real kinds' jobs of `spec` (its synthetic substitution, if any, left out).
// `measured` rates (MeasuredRates) take precedence over the static ones.
// With workers > 0 also simulates the schedule on that many one-thread workers.
// `threads`: torch threads per worker (ThreadSpeedup); `measured_configurations`: the policy
// configurations the measured rates come from (a warning when the plan trains another).
PlanEstimate EstimatePlan(const proto::StudySpec& spec,
                          const std::map<std::string, Rate>& measured = {}, int workers = 0,
                          int threads = 1,
                          const std::vector<std::string>& measured_configurations = {});

// List scheduling of jobs (inputs before dependents, `seconds` each) on `workers` workers;
// by longest remaining path when `critical_path`, else in plan order. Returns the makespan.
double SimulateMakespan(const std::vector<proto::JobSpec>& jobs,
                        const std::vector<double>& seconds, int workers, bool critical_path);

std::string FormatPlanEstimate(const PlanEstimate& plan);
nlohmann::json PlanEstimateJson(const PlanEstimate& plan);

}  // namespace vabs::coordinator
