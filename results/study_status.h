// Where a study stands, read from its file (read-only): `vabs status`, the end-of-run summary
// and the dashboard's status (coordinator/study_status.h formats it for people).
#pragma once

#include <nlohmann/json.hpp>
#include <string>

#include "shared/status.h"

namespace vabs::results {

// {"db", "studies": [{"name", "finished", "finished_at", "jobs": {"pending", "running", "done",
// "failed", "total", "attempts"}, "stages": {stage: {state: n}}, "failures": [{"key", "stage",
// "error"}...] (the first 10), "failures_total", "resumed": [{"key", "stage",
// "resumed_from"}...], "schedule" (results/schedule.h, null until finished), "running": [the
// running jobs with their latest committed progress, results/progress.h]}], "workers": {state:
// n}, "protocol_events": {kind: n}, "coordinator": {"lock_file", "running", "pid"}}. NotFound if
// the file is missing.
Result<nlohmann::json> ReadStudyStatus(const std::string& db_path);

}  // namespace vabs::results
