// Dispatch of job kinds. Placeholder until the orchestrator issue lands the test kinds.
#include "jobs/job.h"

#include "shared/job_kinds.h"

namespace vabs::jobs {

Result<proto::JobResult> RunJob(const proto::JobSpec& spec, const JobContext& context) {
  return Status::FailedPrecondition(std::string("job kind ") + GetJobKind(spec.kind()).name +
                                    " is not built yet");
}

std::vector<std::string> Capabilities() { return {}; }

}  // namespace vabs::jobs
