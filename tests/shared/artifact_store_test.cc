// The artifact store: publish, verify, detect corruption.
#include "shared/artifact_store.h"

#include <gtest/gtest.h>
#include <stdlib.h>

#include <filesystem>
#include <fstream>

namespace vabs {
namespace {

class ArtifactStoreTest : public ::testing::Test {
 protected:
  void SetUp() override {
    char tmpl[] = "/tmp/vabs-store-XXXXXX";
    root_ = mkdtemp(tmpl);
  }
  void TearDown() override { std::filesystem::remove_all(root_); }
  std::string root_;
};

proto::JobResult Result(const std::string& key) {
  proto::JobResult r;
  r.set_key(key);
  r.set_ok(true);
  r.set_digest("d1");
  r.set_applied_seed(42);
  return r;
}

TEST_F(ArtifactStoreTest, CommitThenLoadVerifies) {
  ArtifactStore store(root_);
  const std::string key(64, 'a');
  EXPECT_EQ(store.Load(key).status().code(), StatusCode::kNotFound);
  auto staging = store.CreateStaging(key);
  ASSERT_TRUE(staging.ok());
  std::ofstream(*staging + "/weights.bin") << "0123456789";
  proto::JobResult r = Result(key);
  ASSERT_TRUE(store.Commit(*staging, key, &r).ok());
  ASSERT_EQ(r.artifacts_size(), 1);
  EXPECT_EQ(r.artifacts(0).path(), "weights.bin");
  EXPECT_EQ(r.artifacts(0).size(), 10u);
  auto loaded = store.Load(key);
  ASSERT_TRUE(loaded.ok()) << loaded.status().ToString();
  EXPECT_EQ(loaded->digest(), "d1");
  EXPECT_EQ(loaded->applied_seed(), 42u);
  EXPECT_FALSE(std::filesystem::exists(*staging));

  // A second commit of the same key (another worker) keeps the valid copy.
  auto again = store.CreateStaging(key);
  ASSERT_TRUE(again.ok());
  proto::JobResult r2 = Result(key);
  EXPECT_TRUE(store.Commit(*again, key, &r2).ok());
  EXPECT_TRUE(store.Load(key).ok());
}

TEST_F(ArtifactStoreTest, CorruptFilesAreDetected) {
  ArtifactStore store(root_);
  const std::string key(64, 'b');
  auto staging = store.CreateStaging(key);
  ASSERT_TRUE(staging.ok());
  std::ofstream(*staging + "/data.txt") << "hello";
  proto::JobResult r = Result(key);
  ASSERT_TRUE(store.Commit(*staging, key, &r).ok());

  std::ofstream(store.KeyDir(key) + "/data.txt") << "HELLO";
  auto bad = store.Load(key);
  EXPECT_EQ(bad.status().code(), StatusCode::kCorruption);
  EXPECT_NE(bad.status().message().find("data.txt"), std::string::npos);

  std::ofstream(store.KeyDir(key) + "/MANIFEST") << "not a manifest\n";
  EXPECT_EQ(store.Load(key).status().code(), StatusCode::kCorruption);
  std::filesystem::remove(store.KeyDir(key) + "/MANIFEST");
  EXPECT_EQ(store.Load(key).status().code(), StatusCode::kCorruption);
}

}  // namespace
}  // namespace vabs
