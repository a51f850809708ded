// Placeholder until the perception models land.
#include "jobs/models/perception.h"

namespace vabs::jobs {

Result<std::unique_ptr<PerceptionModel>> PerceptionModel::Load(const std::string& path) {
  return Status::FailedPrecondition(path + ": perception models are not built yet");
}

}  // namespace vabs::jobs
