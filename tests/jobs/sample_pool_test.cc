// SamplePool (jobs/sample_pool.h): a dataset larger than the byte budget streams — Rotate
// visits every shard while the resident samples stay within the budget.
#include "jobs/sample_pool.h"

#include <gtest/gtest.h>

#include <set>

#include "tests/jobs/dataset_fixture.h"

namespace vabs::jobs {
namespace {

using testing::MakeSample;
using testing::ScratchDir;

constexpr int kShards = 12;
constexpr int kPerShard = 4;

DatasetFormat Format() {
  DatasetFormat f;
  f.width = 32;
  f.height = 16;
  return f;
}

// A dataset whose sample k of shard s has episode = s and step = k.
class PoolTest : public ::testing::Test {
 protected:
  void SetUp() override {
    DatasetWriter w(dir_.path(), Format(), kPerShard);
    for (int s = 0; s < kShards; ++s) {
      for (int k = 0; k < kPerShard; ++k) {
        Sample x = MakeSample(Format(), s * 100 + k, 1);
        x.episode = s;
        x.step = k;
        ASSERT_TRUE(w.Add(std::move(x)).ok());
      }
    }
    ASSERT_TRUE(w.Finish().ok());
    auto r = DatasetReader::Open(dir_.path());
    ASSERT_TRUE(r.ok()) << r.status().ToString();
    reader_ = std::make_unique<DatasetReader>(std::move(r).value());
  }
  static int64_t SampleBytes() {
    return 32 * 16 * 4 + static_cast<int64_t>(sizeof(Sample) + sizeof(SampleBox));
  }
  ScratchDir dir_{"sample_pool"};
  std::unique_ptr<DatasetReader> reader_;
};

TEST_F(PoolTest, SmallBudgetStreamsEveryShardWithBoundedMemory) {
  // Budget of three shards: Load stops once it is reached, so at most 3 shards are resident.
  const int64_t budget = 3 * kPerShard * SampleBytes();
  auto pools = SamplePool::Load(*reader_, budget, /*seed=*/5, [](const Sample&) { return true; });
  ASSERT_TRUE(pools.ok()) << pools.status().ToString();
  SamplePool& pool = pools->first;
  EXPECT_FALSE(pool.complete());
  EXPECT_EQ(pools->second.size(), 0);
  const int64_t resident = pool.size();
  EXPECT_GT(resident, 0);
  EXPECT_LE(resident, 3 * kPerShard);

  std::set<uint32_t> seen;
  auto note = [&] {
    for (int64_t i = 0; i < pool.size(); ++i) seen.insert(pool.at(i).episode);
  };
  note();
  EXPECT_LT(static_cast<int>(seen.size()), kShards);
  for (int r = 0; r < kShards; ++r) {
    ASSERT_TRUE(pool.Rotate().ok());
    EXPECT_EQ(pool.size(), resident) << "rotation " << r << " changed what is resident";
    // One shard's samples stay together: each resident episode has all its steps.
    std::multiset<uint32_t> episodes;
    for (int64_t i = 0; i < pool.size(); ++i) episodes.insert(pool.at(i).episode);
    for (uint32_t e : episodes) EXPECT_EQ(static_cast<int>(episodes.count(e)), kPerShard);
    note();
  }
  EXPECT_EQ(static_cast<int>(seen.size()), kShards) << "Rotate must visit every shard";
}

TEST_F(PoolTest, LargeBudgetHoldsEverythingAndSplitsByPredicate) {
  auto pools = SamplePool::Load(*reader_, int64_t{1} << 40, 1,
                                [](const Sample& s) { return s.episode % 4 != 0; });
  ASSERT_TRUE(pools.ok()) << pools.status().ToString();
  auto& [train, held] = *pools;
  EXPECT_TRUE(train.complete());
  EXPECT_EQ(train.size(), 9 * kPerShard);
  EXPECT_EQ(held.size(), 3 * kPerShard);
  for (int64_t i = 0; i < held.size(); ++i) EXPECT_EQ(held.at(i).episode % 4, 0u);
  for (int64_t i = 0; i < train.size(); ++i) EXPECT_NE(train.at(i).episode % 4, 0u);
  const uint32_t first = train.at(0).episode;
  ASSERT_TRUE(train.Rotate().ok());
  EXPECT_EQ(train.at(0).episode, first) << "a complete pool must not rotate";
}

TEST_F(PoolTest, ShardOrderFollowsTheSeed) {
  auto order = [&](uint64_t seed) {
    auto pools = SamplePool::Load(*reader_, kPerShard * SampleBytes(), seed,
                                  [](const Sample&) { return true; });
    EXPECT_TRUE(pools.ok());
    std::vector<uint32_t> shards;
    for (int r = 0; r < kShards; ++r) {
      shards.push_back(pools->first.at(0).episode);
      EXPECT_TRUE(pools->first.Rotate().ok());
    }
    return shards;
  };
  EXPECT_EQ(order(3), order(3));
  EXPECT_NE(order(3), order(4));
}

TEST_F(PoolTest, CorruptShardMidStreamIsCorruptionNamingIt) {
  auto pools = SamplePool::Load(*reader_, kPerShard * SampleBytes(), 9,
                                [](const Sample&) { return true; });
  ASSERT_TRUE(pools.ok());
  for (int s = 0; s < kShards; ++s) {
    char name[32];
    std::snprintf(name, sizeof(name), "/shard-%05d.vds", s);
    testing::WriteFile(dir_.path() + name, "garbage");
  }
  const Status st = pools->first.Rotate();
  ASSERT_FALSE(st.ok());
  EXPECT_EQ(st.code(), StatusCode::kCorruption);
  EXPECT_NE(st.message().find(dir_.path() + "/shard-"), std::string::npos) << st.ToString();
}

}  // namespace
}  // namespace vabs::jobs
