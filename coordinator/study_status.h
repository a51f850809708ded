// Where a study stands, read from its file (read-only): `vabs status`, the end-of-run summary.
#pragma once

#include <nlohmann/json.hpp>
#include <string>

#include "shared/status.h"

namespace vabs::coordinator {

// {"db", "studies": [{"name", "finished", "jobs": {"pending", "running", "done", "failed",
// "total"}, "stages": {stage: {state: n}}, "failures": [{"key", "stage", "error"}...]}],
// "workers": {state: n}, "protocol_events": {kind: n}}. NotFound if the file is missing.
Result<nlohmann::json> ReadStudyStatus(const std::string& db_path);

// The status as a table for people: one line per stage with its counts.
std::string FormatStudyStatus(const nlohmann::json& status);

}  // namespace vabs::coordinator
