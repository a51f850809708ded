// Envelope codec: magic + protobuf, with every bad input turned into Corruption.
#include "shared/wire.h"

namespace vabs {

std::string EncodeEnvelope(const proto::Envelope& envelope) {
  std::string out(kWireMagic);
  if (envelope.protocol_version() == 0) {
    proto::Envelope copy = envelope;
    copy.set_protocol_version(kProtocolVersion);
    copy.AppendToString(&out);
  } else {
    envelope.AppendToString(&out);
  }
  return out;
}

Result<proto::Envelope> DecodeEnvelope(std::string_view frame) {
  if (frame.size() < kWireMagic.size() || frame.substr(0, kWireMagic.size()) != kWireMagic) {
    return Status::Corruption("frame of " + std::to_string(frame.size()) +
                              " bytes does not start with the \"VABS\" magic; is the peer a vabs "
                              "process of a compatible version?");
  }
  proto::Envelope envelope;
  const std::string_view body = frame.substr(kWireMagic.size());
  if (!envelope.ParseFromArray(body.data(), static_cast<int>(body.size()))) {
    return Status::Corruption("envelope of " + std::to_string(body.size()) +
                              " bytes does not parse (truncated or garbage)");
  }
  if (envelope.body_case() == proto::Envelope::BODY_NOT_SET) {
    return Status::Corruption("envelope (protocol version " +
                              std::to_string(envelope.protocol_version()) +
                              ") carries no known message type");
  }
  return envelope;
}

const char* BodyName(const proto::Envelope& envelope) {
  switch (envelope.body_case()) {
    case proto::Envelope::kReady:
      return "ready";
    case proto::Envelope::kAssign:
      return "assign";
    case proto::Envelope::kHeartbeat:
      return "heartbeat";
    case proto::Envelope::kProgress:
      return "progress";
    case proto::Envelope::kResult:
      return "result";
    case proto::Envelope::kRelease:
      return "release";
    case proto::Envelope::kIdle:
      return "idle";
    case proto::Envelope::kReject:
      return "reject";
    case proto::Envelope::kShutdown:
      return "shutdown";
    case proto::Envelope::BODY_NOT_SET:
      break;
  }
  return "empty";
}

}  // namespace vabs
