// train_perception: placeholder until the perception models land (jobs/models/perception.cc).
#include "jobs/kinds.h"

namespace vabs::jobs {

Result<proto::JobResult> RunTrainPerception(const proto::JobSpec& spec, const JobContext& context) {
  return Deterministic(StartResult(spec), "train_perception is not built yet");
}

}  // namespace vabs::jobs
