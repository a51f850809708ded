// The closed registry of job kinds as data: names and versions. Shared by the coordinator
// (which hashes versions into job keys) and the worker (which runs the kinds), so that
// neither needs the other's code.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "shared/proto/common.pb.h"
#include "shared/status.h"

namespace vabs {

struct JobKindInfo {
  proto::JobKind kind;
  const char* name;      // "hash_chain"
  uint32_t version;      // bump when the kind's behaviour (and so its results) changes
};

// All kinds, in enum order.
const std::vector<JobKindInfo>& AllJobKinds();
// The info of a kind; asserts that the kind is registered.
const JobKindInfo& GetJobKind(proto::JobKind kind);
// The longest one attempt of a kind may run before the coordinator ends it as timed out, when
// the study sets no retry.max_job_s: generous, it catches a hung job, not a slow one.
int64_t DefaultMaxJobSeconds(proto::JobKind kind);
// Looks a kind up by name; InvalidArgument (listing the names) if unknown.
Result<proto::JobKind> JobKindFromName(const std::string& name);

}  // namespace vabs
