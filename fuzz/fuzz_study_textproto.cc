// libFuzzer: study spec text (a user's file, or one a cluster job is handed) -> StudySpec.
// Must never crash, hang or leak; on success the message prints and re-parses to itself.
#include <cstddef>
#include <cstdint>
#include <string>

#include "shared/proto/study.pb.h"
#include "shared/status.h"
#include "shared/textproto.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  vabs::proto::StudySpec spec;
  const vabs::Status status = vabs::ParseTextProto(text, "fuzz.textproto", &spec);
  if (!status.ok()) {
    VABS_CHECK(!status.message().empty());  // an error names what failed
    return 0;
  }
  vabs::proto::StudySpec again;
  VABS_CHECK(vabs::ParseTextProto(spec.DebugString(), "again", &again).ok());
  VABS_CHECK(again.SerializeAsString() == spec.SerializeAsString());
  return 0;
}
