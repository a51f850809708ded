// Content-hash keys of jobs (docs/design.md): same key => same result, so a finished key never
// runs again.
#pragma once

#include <string>

#include "shared/proto/job.pb.h"

namespace vabs {

// The key of a job: sha256 over its kind name and version, its seed, the sorted keys of its
// inputs and the deterministic serialization of its params. Labels and the key field itself
// are not part of it. Returns 64 hex characters.
std::string ComputeJobKey(const proto::JobSpec& spec);

// Fills spec->kind_version from the registry and spec->key from ComputeJobKey.
void FinalizeJobSpec(proto::JobSpec* spec);

}  // namespace vabs
