// The test job kinds: deterministic results that depend on seed and inputs, failures as
// values, cancellation.
#include <gtest/gtest.h>

#include <atomic>
#include <thread>

#include "jobs/job.h"
#include "shared/job_key.h"

namespace vabs::jobs {
namespace {

proto::JobSpec HashChain(uint64_t seed, uint64_t iterations, std::vector<std::string> inputs = {}) {
  proto::JobSpec spec;
  spec.set_kind(proto::HASH_CHAIN);
  spec.mutable_hash_chain()->set_iterations(iterations);
  spec.set_seed(seed);
  for (auto& i : inputs) spec.add_input_keys(i);
  FinalizeJobSpec(&spec);
  return spec;
}

TEST(Jobs, HashChainIsDeterministicAndDependsOnSeedAndInputs) {
  JobContext context;
  auto a = RunJob(HashChain(1, 5000), context);
  auto b = RunJob(HashChain(1, 5000), context);
  auto c = RunJob(HashChain(2, 5000), context);
  auto d = RunJob(HashChain(1, 5000, {std::string(64, 'f')}), context);
  ASSERT_TRUE(a.ok() && b.ok() && c.ok() && d.ok());
  EXPECT_TRUE(a->ok());
  EXPECT_EQ(a->digest().size(), 64u);
  EXPECT_EQ(a->digest(), b->digest());
  EXPECT_NE(a->digest(), c->digest());
  EXPECT_NE(a->digest(), d->digest());
  EXPECT_EQ(a->applied_seed(), 1u);
}

TEST(Jobs, FailIsADeterministicFailedResult) {
  proto::JobSpec spec;
  spec.set_kind(proto::FAIL);
  spec.mutable_fail()->set_message("boom");
  FinalizeJobSpec(&spec);
  auto r = RunJob(spec, JobContext());
  ASSERT_TRUE(r.ok());
  EXPECT_FALSE(r->ok());
  EXPECT_EQ(r->failure(), proto::DETERMINISTIC);
  EXPECT_EQ(r->error(), "boom");
}

TEST(Jobs, SleepStopsWhenCancelled) {
  proto::JobSpec spec;
  spec.set_kind(proto::SLEEP);
  spec.mutable_sleep()->set_ms(60000);
  FinalizeJobSpec(&spec);
  std::atomic<bool> cancelled{false};
  JobContext context;
  context.cancelled = &cancelled;
  std::thread canceller([&] {
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
    cancelled = true;
  });
  const auto t0 = std::chrono::steady_clock::now();
  auto r = RunJob(spec, context);
  canceller.join();
  EXPECT_EQ(r.status().code(), StatusCode::kCancelled);
  EXPECT_LT(std::chrono::steady_clock::now() - t0, std::chrono::seconds(5));
}

TEST(Jobs, RealKindWithBadParamsIsADeterministicFailure) {
  proto::JobSpec spec;
  spec.set_kind(proto::TRAIN_POLICY);
  spec.mutable_train_policy();  // no iterations, no input
  FinalizeJobSpec(&spec);
  auto r = RunJob(spec, JobContext());
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_FALSE(r->ok());
  EXPECT_EQ(r->failure(), proto::DETERMINISTIC);
  EXPECT_NE(r->error().find("iterations must be > 0"), std::string::npos) << r->error();
}

}  // namespace
}  // namespace vabs::jobs
