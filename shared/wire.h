// The versioned wire envelope between coordinator and workers (docs/design.md): every ZeroMQ
// frame is the 4-byte magic "VABS" followed by a serialized proto::Envelope.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>

#include "shared/proto/protocol.pb.h"
#include "shared/status.h"

namespace vabs {

// Bump when a message changes meaning; READY carries it, the coordinator rejects others.
constexpr uint32_t kProtocolVersion = 2;
// The frame prefix.
constexpr std::string_view kWireMagic = "VABS";
// Largest frame either side accepts (ZMQ_MAXMSGSIZE).
constexpr int64_t kMaxFrameBytes = 64ll << 20;

// Bounds on message fields (beyond the frame size): the coordinator refuses the rest.
constexpr int kMaxThreads = 256;             // READY threads, as `vabs worker --threads`
constexpr size_t kMaxIdBytes = 128;          // worker ids, lease tokens, job keys
constexpr size_t kMaxNameBytes = 256;        // hostnames, versions, kinds, metric names
constexpr size_t kMaxTextBytes = 64 << 10;   // errors, reasons
constexpr int kMaxCapabilities = 64;
constexpr int kMaxLeasesPerMessage = 1024;   // a heartbeat's lease list
constexpr int kMaxResultRows = 1 << 20;      // metrics, episodes, curve points, ... each

// InvalidArgument naming the field when a worker-sent message (READY, HEARTBEAT, PROGRESS,
// RESULT's envelope, RELEASE) is out of bounds. The JobResult inside a RESULT is checked by
// CheckJobResult, since a bad result is its job's failure rather than a protocol error.
Status CheckEnvelope(const proto::Envelope& envelope);

// InvalidArgument naming what is wrong with a job result before it reaches the database: a
// NaN or infinite value ("metric miou is NaN"), an episode without an outcome, a field out of
// bounds. A result that fails this is its job's deterministic failure.
Status CheckJobResult(const proto::JobResult& result);

// Serializes `envelope` behind the magic. Sets protocol_version when it is 0.
std::string EncodeEnvelope(const proto::Envelope& envelope);
// Parses a frame. Corruption when the magic is missing, the bytes do not parse, or no body is
// set (an unknown message type from a newer peer arrives as an empty body). The protocol
// version is not checked here: the receiver decides what to do with an old one.
Result<proto::Envelope> DecodeEnvelope(std::string_view frame);

// The name of the body type ("ready", "assign", ...) or "empty".
const char* BodyName(const proto::Envelope& envelope);

}  // namespace vabs
