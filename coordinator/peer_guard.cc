// The peer guard (peer_guard.h): bounds, rate limits and bans of inbound frames.
#include "coordinator/peer_guard.h"

#include <algorithm>

#include "shared/log.h"
#include "shared/wire.h"

namespace vabs::coordinator {

Admission PeerGuard::Admit(const std::string& identity, const std::string& peer, size_t frames,
                           std::string_view payload, Clock::time_point now) {
  if (Banned(peer, now)) {
    Admission a;
    a.event = "banned_peer_frame";
    a.detail = "from " + peer;
    return a;
  }
  if (frames != 2) return Refuse(peer, now, "bad_framing", std::to_string(frames) + " frames");
  auto decoded = DecodeEnvelope(payload);
  if (!decoded.ok()) {
    const std::string& m = decoded.status().message();
    const char* kind = m.find("magic") != std::string::npos              ? "bad_magic"
                       : m.find("no known message") != std::string::npos ? "unknown_message_type"
                                                                         : "truncated_or_garbage";
    return Refuse(peer, now, kind, m);
  }
  proto::Envelope& env = *decoded;
  if (env.protocol_version() != kProtocolVersion) {
    Admission a = Refuse(peer, now, "wrong_protocol_version",
                         "version " + std::to_string(env.protocol_version()));
    a.reject_reason = "protocol version " + std::to_string(env.protocol_version()) +
                      " is not this coordinator's (" + std::to_string(kProtocolVersion) +
                      "); run a worker of the same vabs build";
    return a;
  }
  if (Status bounds = CheckEnvelope(env); !bounds.ok()) {
    return Refuse(peer, now, "out_of_bounds", bounds.message());
  }
  // RESULTs are not rate limited: they are bounded by the jobs handed out.
  if (!env.has_result() && !WithinRate(identity, now)) {
    return Refuse(peer, now, "rate_limited", std::string(BodyName(env)) + " from " + peer);
  }
  Admission a;
  a.accepted = true;
  a.message = std::move(env);
  return a;
}

Admission PeerGuard::Refuse(const std::string& peer, Clock::time_point now, std::string event,
                            std::string detail) {
  Admission a;
  a.event = std::move(event);
  a.detail = std::move(detail);
  a.dropped = Strike(peer, now, &a);
  return a;
}

bool PeerGuard::Banned(const std::string& peer, Clock::time_point now) {
  auto it = bad_peers_.find(peer);
  if (it == bad_peers_.end()) return false;
  if (now < it->second.banned_until) return true;
  if (it->second.strikes >= options_.max_bad_frames) bad_peers_.erase(it);  // served its time
  return false;
}

bool PeerGuard::Strike(const std::string& peer, Clock::time_point now, Admission* a) {
  BadPeer& bad = bad_peers_[peer];
  bad.last_strike = now;
  if (++bad.strikes < options_.max_bad_frames) return false;
  bad.banned_until = now + options_.ban_duration;
  ++peers_banned_;
  VABS_LOG(Warning) << "dropped peer " << peer << ": " << bad.strikes
                    << " malformed frames; ignoring it for " << options_.ban_duration.count()
                    << " ms";
  a->drop_reason = "too many malformed frames (" + std::to_string(bad.strikes) + "); dropped";
  return true;
}

bool PeerGuard::WithinRate(const std::string& identity, Clock::time_point now) {
  const double rate = options_.messages_per_s, burst = 2 * rate;
  auto [it, fresh] = buckets_.try_emplace(identity);
  Bucket& b = it->second;
  if (fresh) {
    b.tokens = burst;  // full on first use
  } else {
    b.tokens =
        std::min(burst, b.tokens + rate * std::chrono::duration<double>(now - b.refilled).count());
  }
  b.refilled = now;
  if (b.tokens < 1) return false;
  b.tokens -= 1;
  return true;
}

void PeerGuard::Forget(Clock::time_point now) {
  for (auto it = bad_peers_.begin(); it != bad_peers_.end();) {
    const bool stale =
        now >= it->second.banned_until && now - it->second.last_strike > options_.ban_duration;
    it = stale ? bad_peers_.erase(it) : std::next(it);
  }
  // A bucket left alone for burst / rate seconds is full again: the same as no bucket.
  const double rate = options_.messages_per_s;
  for (auto it = buckets_.begin(); it != buckets_.end();) {
    const double idle_s = std::chrono::duration<double>(now - it->second.refilled).count();
    it = idle_s * rate >= 2 * rate ? buckets_.erase(it) : std::next(it);
  }
}

}  // namespace vabs::coordinator
