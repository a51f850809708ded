// The peer guard (coordinator/peer_guard.h): bounds, rate limits and bans, with an injected
// clock and plain frames.
#include "coordinator/peer_guard.h"

#include <gtest/gtest.h>

#include "shared/wire.h"

namespace vabs::coordinator {
namespace {

using Clock = PeerGuard::Clock;
using std::chrono::milliseconds;

std::string ReadyFrame() {
  proto::Envelope env;
  env.mutable_ready()->set_worker_id("w1");
  env.mutable_ready()->set_threads(1);
  return EncodeEnvelope(env);
}

std::string HeartbeatFrame() {
  proto::Envelope env;
  env.mutable_heartbeat();
  return EncodeEnvelope(env);
}

std::string ResultFrame() {
  proto::Envelope env;
  env.mutable_result()->set_lease_token("0123456789abcdef");
  return EncodeEnvelope(env);
}

PeerGuardOptions Options() {
  PeerGuardOptions o;
  o.max_bad_frames = 3;
  o.ban_duration = milliseconds(10000);
  o.messages_per_s = 10;
  return o;
}

const Clock::time_point t0 = Clock::time_point{} + std::chrono::hours(1);

TEST(PeerGuard, AcceptsAWellFormedMessage) {
  PeerGuard g(Options());
  Admission a = g.Admit("conn", "id:conn", 2, ReadyFrame(), t0);
  EXPECT_TRUE(a.accepted);
  EXPECT_TRUE(a.event.empty());
  EXPECT_EQ(a.message.ready().worker_id(), "w1");
}

TEST(PeerGuard, NamesWhatIsWrongWithAFrame) {
  PeerGuard g(Options());
  EXPECT_EQ(g.Admit("c", "id:c", 3, ReadyFrame(), t0).event, "bad_framing");
  EXPECT_EQ(g.Admit("d", "id:d", 2, "XXXX" + ReadyFrame().substr(4), t0).event, "bad_magic");
  EXPECT_EQ(g.Admit("e", "id:e", 2, std::string(kWireMagic) + "\xff\xff\xff", t0).event,
            "truncated_or_garbage");
  proto::Envelope big;
  big.mutable_ready()->set_worker_id(std::string(kMaxIdBytes + 1, 'w'));
  const Admission a = g.Admit("f", "id:f", 2, EncodeEnvelope(big), t0);
  EXPECT_FALSE(a.accepted);
  EXPECT_EQ(a.event, "out_of_bounds");
  EXPECT_FALSE(a.dropped);  // one strike each
}

TEST(PeerGuard, WrongProtocolVersionIsToldWhy) {
  PeerGuard g(Options());
  proto::Envelope env;
  env.set_protocol_version(kProtocolVersion + 1);
  env.mutable_ready()->set_worker_id("w1");
  const Admission a = g.Admit("c", "id:c", 2, EncodeEnvelope(env), t0);
  EXPECT_FALSE(a.accepted);
  EXPECT_EQ(a.event, "wrong_protocol_version");
  EXPECT_NE(a.reject_reason.find("run a worker of the same vabs build"), std::string::npos);
}

TEST(PeerGuard, BansAfterMaxBadFramesForTheBanDuration) {
  PeerGuard g(Options());
  EXPECT_FALSE(g.Admit("c", "key:K", 2, "garbage", t0).dropped);
  EXPECT_FALSE(g.Admit("c", "key:K", 2, "garbage", t0).dropped);
  const Admission third = g.Admit("c", "key:K", 2, "garbage", t0);
  EXPECT_TRUE(third.dropped);
  EXPECT_EQ(third.drop_reason, "too many malformed frames (3); dropped");
  EXPECT_EQ(g.peers_banned(), 1);
  // The key is banned on any connection: even good frames are ignored, without strikes.
  const Admission banned = g.Admit("other", "key:K", 2, ReadyFrame(), t0 + milliseconds(9999));
  EXPECT_FALSE(banned.accepted);
  EXPECT_EQ(banned.event, "banned_peer_frame");
  EXPECT_FALSE(banned.dropped);
  // Another peer is not affected; the ban ends after ban_duration.
  EXPECT_TRUE(g.Admit("c2", "key:L", 2, ReadyFrame(), t0).accepted);
  EXPECT_TRUE(g.Admit("c", "key:K", 2, ReadyFrame(), t0 + milliseconds(10000)).accepted);
  EXPECT_EQ(g.peers_banned(), 1);
}

TEST(PeerGuard, RateLimitsWellFormedMessagesButNotResults) {
  PeerGuard g(Options());  // 10/s, burst 20
  for (int i = 0; i < 20; ++i) {
    ASSERT_TRUE(g.Admit("c", "id:c", 2, HeartbeatFrame(), t0).accepted) << i;
  }
  const Admission flood = g.Admit("c", "id:c", 2, HeartbeatFrame(), t0);
  EXPECT_FALSE(flood.accepted);
  EXPECT_EQ(flood.event, "rate_limited");
  EXPECT_EQ(flood.detail, "heartbeat from id:c");
  EXPECT_TRUE(g.Admit("c", "id:c", 2, ResultFrame(), t0).accepted);     // bounded by the jobs
  EXPECT_TRUE(g.Admit("d", "id:d", 2, HeartbeatFrame(), t0).accepted);  // per connection
  // 100 ms later one token is back.
  EXPECT_TRUE(g.Admit("c", "id:c", 2, HeartbeatFrame(), t0 + milliseconds(100)).accepted);
  EXPECT_FALSE(g.Admit("c", "id:c", 2, HeartbeatFrame(), t0 + milliseconds(100)).accepted);
}

TEST(PeerGuard, ForgetsOldStrikesAndFullBuckets) {
  PeerGuard g(Options());
  EXPECT_FALSE(g.Admit("c", "id:c", 2, "garbage", t0).accepted);
  EXPECT_TRUE(g.Admit("d", "id:d", 2, HeartbeatFrame(), t0).accepted);
  EXPECT_EQ(g.tracked_peers(), 1u);
  EXPECT_EQ(g.tracked_connections(), 1u);
  g.Forget(t0 + milliseconds(1999));
  EXPECT_EQ(g.tracked_connections(), 1u);  // not full yet
  g.Forget(t0 + milliseconds(2000));
  EXPECT_EQ(g.tracked_connections(), 0u);
  EXPECT_EQ(g.tracked_peers(), 1u);
  g.Forget(t0 + milliseconds(10001));
  EXPECT_EQ(g.tracked_peers(), 0u);
  // A forgotten peer starts again from no strikes.
  EXPECT_FALSE(g.Admit("c", "id:c", 2, "garbage", t0 + milliseconds(10002)).dropped);
  EXPECT_FALSE(g.Admit("c", "id:c", 2, "garbage", t0 + milliseconds(10002)).dropped);
}

}  // namespace
}  // namespace vabs::coordinator
