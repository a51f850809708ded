// libFuzzer: the wire envelope decoder, which sees every ZeroMQ frame any peer sends.
// Any input: Corruption or an envelope with a body that re-encodes and decodes to itself, and
// whose bounds checks (CheckEnvelope, CheckJobResult) answer OK or InvalidArgument.
#include <cstddef>
#include <cstdint>
#include <string_view>

#include "shared/wire.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string_view frame(reinterpret_cast<const char*>(data), size);
  auto envelope = vabs::DecodeEnvelope(frame);
  if (!envelope.ok()) {
    VABS_CHECK(envelope.status().code() == vabs::StatusCode::kCorruption);
    return 0;
  }
  VABS_CHECK(envelope->body_case() != vabs::proto::Envelope::BODY_NOT_SET);
  // The encoder fills in a missing version; compare against what it promises to send.
  if (envelope->protocol_version() == 0) envelope->set_protocol_version(vabs::kProtocolVersion);
  const std::string again = vabs::EncodeEnvelope(*envelope);
  auto decoded = vabs::DecodeEnvelope(again);
  VABS_CHECK(decoded.ok());
  VABS_CHECK(decoded->SerializeAsString() == envelope->SerializeAsString());
  VABS_CHECK(std::string_view(vabs::BodyName(*decoded)) == vabs::BodyName(*envelope));
  // The bounds checks the coordinator runs on every message: OK or InvalidArgument, never more.
  const vabs::Status bounds = vabs::CheckEnvelope(*envelope);
  VABS_CHECK(bounds.ok() || bounds.code() == vabs::StatusCode::kInvalidArgument);
  if (envelope->has_result()) {
    const vabs::Status valid = vabs::CheckJobResult(envelope->result().result());
    VABS_CHECK(valid.ok() || valid.code() == vabs::StatusCode::kInvalidArgument);
  }
  return 0;
}
