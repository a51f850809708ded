// Study spec -> job DAG (DESIGN §2). Loading validates the whole spec first, so a bad spec
// stops before anything runs, with file:line:col and the field named.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "shared/proto/job.pb.h"
#include "shared/proto/study.pb.h"
#include "shared/status.h"

namespace vabs::coordinator {

// The stages of a study's DAG, in dependency order (JobLabels.stage).
const std::vector<std::string>& StageNames();

// Reads, parses and validates a study spec. InvalidArgument with "file:line:col: field ...:
// what is wrong; how to fix it" on the first problems found (several lines if several).
Result<proto::StudySpec> LoadStudySpec(const std::string& path);
// Parses and validates spec text; `source_name` prefixes the messages.
Result<proto::StudySpec> ParseStudySpec(const std::string& text, const std::string& source_name);

// Expands a valid spec into its jobs, inputs before dependents, every job finalized (seed
// derived from the study seed and the job's grid position, kind version, key). With
// `synthetic` set, every job runs the synthetic kind instead (FAIL for fail_stages), keeping
// its seed, labels and inputs so that keys stay distinct.
std::vector<proto::JobSpec> PlanStudy(const proto::StudySpec& spec);

// InvalidArgument if a planned job has no kind (every kind of the registry is runnable).
Status CheckRunnable(const std::vector<proto::JobSpec>& jobs, const std::string& source_name);

// A flat plan of `n` independent NOOP jobs with distinct seeds (benchmarks, tests).
std::vector<proto::JobSpec> NoopPlan(int64_t n, uint64_t seed);

}  // namespace vabs::coordinator
