// Where a study stands, for people: `vabs status` and the end-of-run summary, from the status
// results::ReadStudyStatus reads (results/study_status.h).
#pragma once

#include <nlohmann/json.hpp>
#include <string>

#include "shared/status.h"

namespace vabs::coordinator {

// The status as a table for people: one line per stage with its counts, then the running jobs.
std::string FormatStudyStatus(const nlohmann::json& status);

// One running job (an object of the "running" list) for people, e.g.
// "train_policy priv6 s1 240/400 loss 0.091 372 samples/s ETA 41s"; loss, samples/s and ETA
// are left out where the kind reports none, and a job without progress yet says so, as does
// one queued on its worker (prefetched, not started).
std::string FormatRunningJob(const nlohmann::json& job);

// Seconds as "41s", "6m02s" or "2h05m"; "?" when negative (unknown).
std::string FormatSeconds(double s);

}  // namespace vabs::coordinator
