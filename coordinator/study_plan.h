// Study spec -> job DAG (docs/design.md). Loading validates the whole spec first, so a bad spec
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

// A standard or hybrid variant trains a perception net.
bool NeedsPerception(const proto::Variant& v);

// The policy options a variant's policies train with: the study's `policy`, the fields the
// variant's own `policy { }` sets replacing the study's.
proto::PolicySpec PolicyOf(const proto::StudySpec& spec, const proto::Variant& v);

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

// The training seeds a study plans at first: training_seeds, or 1..seeds.min for adaptive
// seeds without a list.
std::vector<uint64_t> TrainingSeeds(const proto::StudySpec& spec);
// The k-th seed adaptive seeds add to a variant (k = 1, 2, ...): the largest planned seed + k,
// the same sequence in every variant and every run.
uint64_t AddedTrainingSeed(const proto::StudySpec& spec, int k);
// The key of the job a variant's policies train on (its abstract job, or the control set for
// an rgb variant) in a plan made by PlanStudy; empty if the plan has no such variant.
std::string PolicyInputKey(const std::vector<proto::JobSpec>& plan, const std::string& variant);
// The jobs of one more training seed of `variant`: its train_policy job reading
// `policy_input` and its evaluate jobs, finalized exactly as PlanStudy would have made them
// had the seed been listed (same keys).
std::vector<proto::JobSpec> PlanSeed(const proto::StudySpec& spec, const std::string& variant,
                                     uint64_t training_seed, const std::string& policy_input);

// InvalidArgument if a planned job has no kind (every kind of the registry is runnable).
Status CheckRunnable(const std::vector<proto::JobSpec>& jobs, const std::string& source_name);

// A flat plan of `n` independent NOOP jobs with distinct seeds (benchmarks, tests).
std::vector<proto::JobSpec> NoopPlan(int64_t n, uint64_t seed);

}  // namespace vabs::coordinator
