// The study's job kinds (docs/design.md), one file each; RunJob (jobs/job.cc) dispatches to them.
// Internal to jobs/. Each returns a JobResult (ok, or a failure with its class) or a Status:
// Cancelled means "hand the job back"; any other Status is a transient failure.
#pragma once

#include "jobs/job.h"

namespace vabs::jobs {

Result<proto::JobResult> RunCollect(const proto::JobSpec& spec, const JobContext& context);
Result<proto::JobResult> RunTrainPerception(const proto::JobSpec& spec, const JobContext& context);
Result<proto::JobResult> RunAbstract(const proto::JobSpec& spec, const JobContext& context);
Result<proto::JobResult> RunTrainPolicy(const proto::JobSpec& spec, const JobContext& context);
Result<proto::JobResult> RunEvaluate(const proto::JobSpec& spec, const JobContext& context);

// Torch's intra-op threads for this job (torch-free declaration; jobs/models/torch_util.cc).
void SetComputeThreads(int threads);

// A job result that starts with the spec's key, seed and this build's code version.
proto::JobResult StartResult(const proto::JobSpec& spec);
// Marks `r` as a deterministic failure (bad input, corrupt artifact, diverged training): the
// coordinator records it and does not retry.
proto::JobResult Deterministic(proto::JobResult r, const std::string& error);
// The folder of input `key` in the store.
std::string InputDir(const JobContext& context, const std::string& key);
// The folder of the input of `spec` that holds `file` (e.g. "control/index.json"):
// NotFound naming the file if no input has it.
Result<std::string> InputWithFile(const proto::JobSpec& spec, const JobContext& context,
                                  const std::string& file);

}  // namespace vabs::jobs
