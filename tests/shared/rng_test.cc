// The seeded RNG is deterministic, stream-separated and roughly uniform.
#include "shared/rng.h"

#include <gtest/gtest.h>

namespace vabs {
namespace {

TEST(Rng, SameSeedSameSequence) {
  Rng a(42), b(42);
  for (int i = 0; i < 1000; ++i) ASSERT_EQ(a.NextU64(), b.NextU64());
}

TEST(Rng, DifferentSeedsDiffer) {
  Rng a(1), b(2);
  int same = 0;
  for (int i = 0; i < 100; ++i) same += a.NextU64() == b.NextU64();
  EXPECT_EQ(same, 0);
}

TEST(Rng, DeriveSeedSeparatesStreams) {
  EXPECT_NE(DeriveSeed(7, 1), DeriveSeed(7, 2));
  EXPECT_NE(DeriveSeed(7, 1), DeriveSeed(8, 1));
  EXPECT_EQ(DeriveSeed(7, 1), DeriveSeed(7, 1));
  // Stored seeds depend on this value staying the same across releases.
  EXPECT_EQ(SplitMix64(0), 0xE220A8397B1DCDAFull);
}

TEST(Rng, UniformMeanAndRange) {
  Rng r(3);
  double sum = 0;
  for (int i = 0; i < 100000; ++i) {
    const double u = r.Uniform();
    ASSERT_GE(u, 0.0);
    ASSERT_LT(u, 1.0);
    sum += u;
  }
  EXPECT_NEAR(sum / 100000, 0.5, 0.01);
}

TEST(Rng, IntIsInclusive) {
  Rng r(5);
  bool lo = false, hi = false;
  for (int i = 0; i < 1000; ++i) {
    const int64_t v = r.Int(-2, 2);
    ASSERT_GE(v, -2);
    ASSERT_LE(v, 2);
    lo |= v == -2;
    hi |= v == 2;
  }
  EXPECT_TRUE(lo && hi);
}

}  // namespace
}  // namespace vabs
