// Envelope codec: magic + protobuf, with every bad input turned into Corruption.
#include "shared/wire.h"

#include <cmath>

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

namespace {

Status TooLong(const std::string& field, size_t size, size_t limit) {
  return Status::InvalidArgument(field + " is " + std::to_string(size) + " bytes, over the limit of " +
                                 std::to_string(limit));
}

Status CheckLength(const std::string& field, const std::string& value, size_t limit) {
  return value.size() > limit ? TooLong(field, value.size(), limit) : Status::Ok();
}

Status CheckCount(const std::string& field, int count, int limit) {
  if (count <= limit) return Status::Ok();
  return Status::InvalidArgument(field + " has " + std::to_string(count) +
                                 " entries, over the limit of " + std::to_string(limit));
}

// "is NaN" / "is infinite" / "" for a finite value.
const char* NonFinite(double v) {
  if (std::isnan(v)) return "is NaN";
  if (std::isinf(v)) return "is infinite";
  return nullptr;
}

Status CheckFinite(const std::string& what, double v) {
  const char* bad = NonFinite(v);
  return bad == nullptr ? Status::Ok() : Status::InvalidArgument(what + " " + bad);
}

}  // namespace

Status CheckEnvelope(const proto::Envelope& e) {
  switch (e.body_case()) {
    case proto::Envelope::kReady: {
      const auto& r = e.ready();
      if (r.threads() < 1 || r.threads() > kMaxThreads) {
        return Status::InvalidArgument("ready.threads is " + std::to_string(r.threads()) +
                                       ", outside 1.." + std::to_string(kMaxThreads));
      }
      VABS_RETURN_IF_ERROR(CheckLength("ready.worker_id", r.worker_id(), kMaxIdBytes));
      VABS_RETURN_IF_ERROR(CheckLength("ready.hostname", r.hostname(), kMaxNameBytes));
      VABS_RETURN_IF_ERROR(CheckLength("ready.code_version", r.code_version(), kMaxNameBytes));
      VABS_RETURN_IF_ERROR(
          CheckCount("ready.capabilities", r.capabilities_size(), kMaxCapabilities));
      for (const auto& c : r.capabilities()) {
        VABS_RETURN_IF_ERROR(CheckLength("ready.capabilities[]", c, kMaxNameBytes));
      }
      return Status::Ok();
    }
    case proto::Envelope::kHeartbeat: {
      const auto& h = e.heartbeat();
      VABS_RETURN_IF_ERROR(CheckLength("heartbeat.lease_token", h.lease_token(), kMaxIdBytes));
      VABS_RETURN_IF_ERROR(CheckLength("heartbeat.worker_id", h.worker_id(), kMaxIdBytes));
      VABS_RETURN_IF_ERROR(
          CheckCount("heartbeat.lease_tokens", h.lease_tokens_size(), kMaxLeasesPerMessage));
      for (const auto& t : h.lease_tokens()) {
        VABS_RETURN_IF_ERROR(CheckLength("heartbeat.lease_tokens[]", t, kMaxIdBytes));
      }
      return Status::Ok();
    }
    case proto::Envelope::kProgress: {
      const auto& p = e.progress();
      VABS_RETURN_IF_ERROR(CheckLength("progress.lease_token", p.lease_token(), kMaxIdBytes));
      if (p.step() < 0 || p.total_steps() < 0) {
        return Status::InvalidArgument("progress.step and progress.total_steps must be >= 0");
      }
      return Status::Ok();
    }
    case proto::Envelope::kResult:
      VABS_RETURN_IF_ERROR(
          CheckLength("result.lease_token", e.result().lease_token(), kMaxIdBytes));
      VABS_RETURN_IF_ERROR(CheckLength("result.progress.lease_token",
                                       e.result().progress().lease_token(), kMaxIdBytes));
      return CheckLength("result.worker_id", e.result().worker_id(), kMaxIdBytes);
    case proto::Envelope::kRelease:
      VABS_RETURN_IF_ERROR(
          CheckLength("release.lease_token", e.release().lease_token(), kMaxIdBytes));
      return CheckLength("release.reason", e.release().reason(), kMaxTextBytes);
    default:
      return Status::Ok();  // coordinator-to-worker messages: the receiver decides
  }
}

Status CheckJobResult(const proto::JobResult& r) {
  VABS_RETURN_IF_ERROR(CheckLength("key", r.key(), kMaxIdBytes));
  VABS_RETURN_IF_ERROR(CheckLength("error", r.error(), kMaxTextBytes));
  VABS_RETURN_IF_ERROR(CheckLength("code_version", r.code_version(), kMaxNameBytes));
  VABS_RETURN_IF_ERROR(CheckLength("digest", r.digest(), kMaxNameBytes));
  VABS_RETURN_IF_ERROR(CheckFinite("wall_s", r.wall_s()));
  VABS_RETURN_IF_ERROR(CheckCount("metrics", r.metrics_size(), kMaxResultRows));
  for (const auto& m : r.metrics()) {
    VABS_RETURN_IF_ERROR(CheckLength("metric name", m.name(), kMaxNameBytes));
    VABS_RETURN_IF_ERROR(CheckFinite("metric " + m.name(), m.value()));
  }
  VABS_RETURN_IF_ERROR(CheckCount("artifacts", r.artifacts_size(), kMaxResultRows));
  for (const auto& a : r.artifacts()) {
    VABS_RETURN_IF_ERROR(CheckLength("artifact path", a.path(), kMaxTextBytes));
    VABS_RETURN_IF_ERROR(CheckLength("artifact sha256", a.sha256(), kMaxNameBytes));
  }
  VABS_RETURN_IF_ERROR(CheckCount("episodes", r.episodes_size(), kMaxResultRows));
  for (int i = 0; i < r.episodes_size(); ++i) {
    const auto& ep = r.episodes(i);
    const std::string name = "episode " + std::to_string(i) + " (route " +
                             std::to_string(ep.route()) + ", weather " +
                             std::to_string(ep.weather()) + ")";
    if (ep.outcome() == proto::OUTCOME_UNSPECIFIED || !proto::Outcome_IsValid(ep.outcome())) {
      return Status::InvalidArgument(name + " has no outcome (" + std::to_string(ep.outcome()) +
                                     ")");
    }
    VABS_RETURN_IF_ERROR(CheckFinite(name + " distance_m", ep.distance_m()));
    VABS_RETURN_IF_ERROR(CheckFinite(name + " route_length_m", ep.route_length_m()));
    VABS_RETURN_IF_ERROR(CheckLength(name + " state_hash", ep.state_hash(), kMaxNameBytes));
  }
  VABS_RETURN_IF_ERROR(CheckCount("curve", r.curve_size(), kMaxResultRows));
  for (const auto& p : r.curve()) {
    const std::string at = " at step " + std::to_string(p.step());
    VABS_RETURN_IF_ERROR(CheckFinite("training loss" + at, p.loss()));
    VABS_RETURN_IF_ERROR(CheckFinite("validation loss" + at, p.val_loss()));
    VABS_RETURN_IF_ERROR(CheckFinite("learning rate" + at, p.learning_rate()));
  }
  VABS_RETURN_IF_ERROR(CheckCount("perception", r.perception_size(), kMaxResultRows));
  for (const auto& m : r.perception()) {
    VABS_RETURN_IF_ERROR(CheckLength("perception metric name", m.name(), kMaxNameBytes));
    VABS_RETURN_IF_ERROR(CheckFinite("perception metric " + m.name(), m.value()));
  }
  return Status::Ok();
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
    case proto::Envelope::kAck:
      return "ack";
    case proto::Envelope::kRevoke:
      return "revoke";
    case proto::Envelope::BODY_NOT_SET:
      break;
  }
  return "empty";
}

}  // namespace vabs
