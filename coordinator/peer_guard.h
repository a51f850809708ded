// The coordinator's guard against bad peers: every inbound frame passes Admit, which decodes it
// and checks its framing, protocol version and bounds, and a token-bucket rate limit per
// connection. A peer that sends CoordinatorOptions::max_bad_frames malformed frames is banned
// for ban_duration. Pure (no socket, no clock): `now` comes with every call.
#pragma once

#include <chrono>
#include <cstdint>
#include <string>
#include <string_view>
#include <unordered_map>

#include "shared/proto/job.pb.h"
#include "shared/proto/protocol.pb.h"

namespace vabs::coordinator {

struct PeerGuardOptions {
  int max_bad_frames = 32;
  std::chrono::milliseconds ban_duration{60000};
  // Well-formed messages (all but RESULT) a connection may send per second, with a burst of
  // twice that; each further one counts as a malformed frame.
  double messages_per_s = 24.0;
};

// What to do with one inbound frame.
struct Admission {
  bool accepted = false;    // `message` holds the decoded envelope; hand it on
  proto::Envelope message;  // accepted only
  // Refused: the protocol event to count and log ("bad_magic", "rate_limited", ...).
  std::string event;
  std::string detail;
  // This refusal's strike banned the peer: tell it (`drop_reason`), requeue its leases as
  // lost and forget its worker.
  bool dropped = false;
  std::string drop_reason;
  // Non-empty: answer with a REJECT giving this reason (after the drop, if any): a worker of
  // another protocol version is told why, so that it exits instead of retrying.
  std::string reject_reason;
};

// Not thread safe (the coordinator's loop).
class PeerGuard {
 public:
  using Clock = std::chrono::steady_clock;
  explicit PeerGuard(PeerGuardOptions options) : options_(options) {}

  // Checks one multipart message of `frames` frames whose payload (its last frame) is
  // `payload`, from connection `identity`; `peer` names who gets the strikes: the CURVE key
  // ("key:...", which survives reconnects) or else the identity ("id:...").
  Admission Admit(const std::string& identity, const std::string& peer, size_t frames,
                  std::string_view payload, Clock::time_point now);
  // Forgets old strikes and rate buckets that are full again, so that the maps of one-off
  // peers do not grow for the whole study. Call now and then (the lease expiry timer).
  void Forget(Clock::time_point now);

  int64_t peers_banned() const { return peers_banned_; }
  size_t tracked_peers() const { return bad_peers_.size(); }
  size_t tracked_connections() const { return buckets_.size(); }

 private:
  struct BadPeer {
    int strikes = 0;
    Clock::time_point last_strike;
    Clock::time_point banned_until;  // epoch: not banned
  };
  struct Bucket {  // a token bucket of well-formed messages
    double tokens = 0;
    Clock::time_point refilled;
  };
  bool Banned(const std::string& peer, Clock::time_point now);
  // One malformed frame from `peer`: true if it is banned now.
  bool Strike(const std::string& peer, Clock::time_point now, Admission* a);
  bool WithinRate(const std::string& identity, Clock::time_point now);
  Admission Refuse(const std::string& peer, Clock::time_point now, std::string event,
                   std::string detail);

  PeerGuardOptions options_;
  std::unordered_map<std::string, BadPeer> bad_peers_;  // by CURVE key, else by identity
  std::unordered_map<std::string, Bucket> buckets_;     // by ROUTER identity
  int64_t peers_banned_ = 0;
};

}  // namespace vabs::coordinator
