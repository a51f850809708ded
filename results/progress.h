// The running jobs and their latest progress as the study file records it (job_progress,
// schema v6): what `vabs status` and the dashboard show from another process than the
// coordinator's.
#pragma once

#include <cstdint>
#include <nlohmann/json.hpp>

#include "results/db.h"
#include "shared/status.h"

namespace vabs::results {

// The jobs of study `study_id` (0: of every study in the file) in state running, in plan
// order, at most `limit`: one object each, {"key", "stage", "variant", "training_seed" (null
// without one), "worker", "attempt", "started" (false: leased but waiting on its worker,
// prefetched behind the worker's running job; true for a file older than schema v7), "step",
// "total_steps", "loss", "samples_per_s", "eta_s", "age_s" (seconds since the coordinator
// accepted the update)}. The progress fields are null
// until the coordinator has committed a PROGRESS of the job's current attempt, and for a file
// older than schema v6. Errors: the SQLite error, naming the query.
Result<nlohmann::json> ReadRunningJobs(Db& db, int64_t study_id = 0, int64_t limit = 1000);

}  // namespace vabs::results
