// The study-file reads and writes of the coordinator's planners: adaptive seeds
// (coordinator/adaptive_seeds.h) and the cost model (coordinator/cost_model.h). The job state
// itself goes through StateStore (results/state_store.h).
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "shared/status.h"

namespace vabs::results {

class Db;

// A seed the coordinator added to a variant (a seed_decisions row), in decision order.
struct SeedDecisionRow {
  std::string variant;
  uint64_t training_seed = 0;
  std::optional<double> ci95;  // half-width of the widest cell; none: fewer than 2 seeds
  double target = 0.0;
  std::string town, weather_split, density;  // the widest cell
  int seeds_finished = 0;
  std::string decided_at;
  std::string message;
};

// The variant and seed of every decision of the study, in the order they were taken.
Result<std::vector<SeedDecisionRow>> LoadSeedDecisions(Db& db, int64_t study_id);
Status InsertSeedDecision(Db& db, int64_t study_id, const SeedDecisionRow& decision);

// One trained model's success in one condition (a seed_rates row).
struct SeedRate {
  std::string town, weather_split, density;
  double success = 0.0;
};
// The variant's rows of seed_rates, in training-seed order.
Result<std::vector<SeedRate>> ReadSeedRates(Db& db, const std::string& variant);

// A job of the file as the cost model needs it, in plan (jobs.id) order.
struct JobRun {
  std::string spec;   // serialized vabs.proto.JobSpec
  bool ran = false;   // done by a worker here (not imported from the artifact store)
  double wall_s = 0;  // the work of all its attempts
};
Result<std::vector<JobRun>> ReadJobRuns(Db& db);

}  // namespace vabs::results
