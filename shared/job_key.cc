// Job keys from deterministic protobuf serialization of the params.
#include "shared/job_key.h"

#include <algorithm>
#include <vector>

#include <google/protobuf/io/coded_stream.h>
#include <google/protobuf/io/zero_copy_stream_impl_lite.h>

#include "shared/hash.h"
#include "shared/job_kinds.h"

namespace vabs {
namespace {

std::string DeterministicBytes(const google::protobuf::Message& m) {
  std::string out;
  google::protobuf::io::StringOutputStream stream(&out);
  google::protobuf::io::CodedOutputStream coded(&stream);
  coded.SetSerializationDeterministic(true);
  m.SerializeToCodedStream(&coded);
  coded.Trim();
  return out;
}

}  // namespace

std::string ComputeJobKey(const proto::JobSpec& spec) {
  const JobKindInfo& info = GetJobKind(spec.kind());
  // Only the params oneof: clear everything else from a copy.
  proto::JobSpec params = spec;
  params.clear_key();
  params.clear_labels();
  params.clear_input_keys();
  params.clear_seed();
  params.clear_kind();
  params.clear_kind_version();
  std::vector<std::string> inputs(spec.input_keys().begin(), spec.input_keys().end());
  std::sort(inputs.begin(), inputs.end());

  Sha256 h;
  h.Update("vabs-job-key-v1\n");
  h.Update(info.name);
  h.UpdateU64(info.version);
  h.UpdateU64(spec.seed());
  h.UpdateU64(inputs.size());
  for (const auto& k : inputs) {
    h.UpdateU64(k.size());
    h.Update(k);
  }
  const std::string bytes = DeterministicBytes(params);
  h.UpdateU64(bytes.size());
  h.Update(bytes);
  return h.HexDigest();
}

void FinalizeJobSpec(proto::JobSpec* spec) {
  spec->set_kind_version(GetJobKind(spec->kind()).version);
  spec->set_key(ComputeJobKey(*spec));
}

}  // namespace vabs
