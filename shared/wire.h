// The versioned wire envelope between coordinator and workers (DESIGN §5): every ZeroMQ
// frame is the 4-byte magic "VABS" followed by a serialized proto::Envelope.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>

#include "shared/proto/protocol.pb.h"
#include "shared/status.h"

namespace vabs {

// Bump when a message changes meaning; READY carries it, the coordinator rejects others.
constexpr uint32_t kProtocolVersion = 1;
// The frame prefix.
constexpr std::string_view kWireMagic = "VABS";
// Largest frame either side accepts (ZMQ_MAXMSGSIZE).
constexpr int64_t kMaxFrameBytes = 64ll << 20;

// Serializes `envelope` behind the magic. Sets protocol_version when it is 0.
std::string EncodeEnvelope(const proto::Envelope& envelope);
// Parses a frame. Corruption when the magic is missing, the bytes do not parse, or no body is
// set (an unknown message type from a newer peer arrives as an empty body). The protocol
// version is not checked here: the receiver decides what to do with an old one.
Result<proto::Envelope> DecodeEnvelope(std::string_view frame);

// The name of the body type ("ready", "assign", ...) or "empty".
const char* BodyName(const proto::Envelope& envelope);

}  // namespace vabs
