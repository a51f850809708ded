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

// The unit and amount of work of a job spec. Training samples are counted at the 200x88
// CILRS crop: a larger image counts proportionally more. Evaluation steps are the expert's
// mean NoCrash episode length per density (Town02: 865 / 1,020 / 1,922 steps, docs/benchmarks.md).
// An abstract job's frames are those of the control set it labels: `input_frames`.
JobWork WorkOf(const proto::JobSpec& spec, double input_frames = 0.0);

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
// done jobs that ran (not imported). Kinds without such jobs are absent.
Result<std::map<std::string, Rate>> MeasuredRates(results::Db& db);

}  // namespace vabs::coordinator
