// Job keys depend on exactly the kind, version, seed, inputs and params.
#include "shared/job_key.h"

#include <gtest/gtest.h>

namespace vabs {
namespace {

proto::JobSpec Chain(uint64_t iterations, uint64_t seed) {
  proto::JobSpec spec;
  spec.set_kind(proto::HASH_CHAIN);
  spec.set_seed(seed);
  spec.mutable_hash_chain()->set_iterations(iterations);
  return spec;
}

TEST(JobKey, StableAndHex) {
  const std::string k = ComputeJobKey(Chain(10, 1));
  EXPECT_EQ(k.size(), 64u);
  EXPECT_EQ(k, ComputeJobKey(Chain(10, 1)));
}

TEST(JobKey, ChangesWithParamsSeedAndInputs) {
  const std::string base = ComputeJobKey(Chain(10, 1));
  EXPECT_NE(base, ComputeJobKey(Chain(11, 1)));
  EXPECT_NE(base, ComputeJobKey(Chain(10, 2)));
  auto with_input = Chain(10, 1);
  with_input.add_input_keys("abc");
  EXPECT_NE(base, ComputeJobKey(with_input));
}

TEST(JobKey, IgnoresLabelsAndInputOrder) {
  auto a = Chain(10, 1);
  a.add_input_keys("x");
  a.add_input_keys("y");
  auto b = Chain(10, 1);
  b.add_input_keys("y");
  b.add_input_keys("x");
  b.mutable_labels()->set_variant("priv6");
  EXPECT_EQ(ComputeJobKey(a), ComputeJobKey(b));
}

TEST(JobKey, FinalizeFillsVersionAndKey) {
  auto spec = Chain(3, 4);
  FinalizeJobSpec(&spec);
  EXPECT_EQ(spec.kind_version(), 1u);
  EXPECT_EQ(spec.key(), ComputeJobKey(spec));
}

}  // namespace
}  // namespace vabs
