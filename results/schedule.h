// How well a finished study used its cores: its makespan against the lower bound
// max(total job time / worker threads, the DAG's critical path with each job's measured time).
// Read from the jobs, job_inputs and workers tables of the study file.
#pragma once

#include <cstdint>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "results/db.h"
#include "shared/status.h"

namespace vabs::results {

struct ScheduleSummary {
  std::string study;
  int64_t jobs_run = 0;        // done jobs that ran in this file (not imported from the store)
  double makespan_s = 0.0;     // first job handed out to the last result
  double job_seconds = 0.0;    // sum of the jobs' wall_s (every attempt's work; one thread each)
  int worker_threads = 0;      // most worker threads registered at one time
  double work_bound_s = 0.0;   // job_seconds / worker_threads
  double critical_path_s = 0.0;  // longest input->dependent chain, by measured wall_s
  std::vector<std::string> critical_path;  // its stages, first to last
  double lower_bound_s = 0.0;  // max(work_bound_s, critical_path_s)
  double ratio = 0.0;          // makespan_s / lower_bound_s (>= 1 up to timing noise)
};

// The schedule summary of each finished study in `db` (a study without a finished_at, or
// with no job that ran, has none). Corruption if a job's times do not parse.
Result<std::vector<ScheduleSummary>> ReadScheduleSummaries(Db& db);

// {"makespan_s", "lower_bound_s", "ratio", ...} for --json outputs.
nlohmann::json ScheduleJson(const ScheduleSummary& s);

// Seconds since the epoch of an ISO-8601 UTC time as the coordinator writes it
// ("2026-12-12T13:45:01.123Z", fraction optional). Empty on a malformed time.
std::optional<double> ParseIsoSeconds(const std::string& iso);

}  // namespace vabs::results
