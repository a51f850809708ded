// The wire codec: round trips, and Corruption on every kind of bad input.
#include "shared/wire.h"

#include <gtest/gtest.h>

namespace vabs {
namespace {

TEST(Wire, RoundTripSetsTheProtocolVersion) {
  proto::Envelope env;
  env.mutable_ready()->set_worker_id("w1");
  const std::string frame = EncodeEnvelope(env);
  EXPECT_EQ(frame.substr(0, 4), "VABS");
  auto back = DecodeEnvelope(frame);
  ASSERT_TRUE(back.ok()) << back.status().ToString();
  EXPECT_EQ(back->protocol_version(), kProtocolVersion);
  EXPECT_EQ(back->ready().worker_id(), "w1");
  EXPECT_STREQ(BodyName(*back), "ready");
}

TEST(Wire, BadInputIsCorruption) {
  proto::Envelope env;
  env.mutable_assign()->mutable_job()->set_key(std::string(64, 'a'));
  const std::string frame = EncodeEnvelope(env);
  for (const std::string& bad :
       {std::string(), std::string("VAB"), std::string("XXXX") + frame.substr(4),
        frame.substr(0, frame.size() - 5), std::string("VABS\xff\xff\xff\xff\xff", 9),
        std::string("VABS")}) {
    auto r = DecodeEnvelope(bad);
    ASSERT_FALSE(r.ok()) << "accepted " << bad.size() << " bytes";
    EXPECT_EQ(r.status().code(), StatusCode::kCorruption);
  }
  // Every truncation of a valid frame is refused or decodes to something; it never crashes.
  for (size_t n = 0; n < frame.size(); ++n) (void)DecodeEnvelope(frame.substr(0, n));
}

}  // namespace
}  // namespace vabs
