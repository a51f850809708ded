// The model-file envelope (jobs/models/checkpoint.h): round trip, and Corruption naming the
// file for every truncation, every flipped byte, a wrong magic, version or kind.
#include "jobs/models/checkpoint.h"

#include <gtest/gtest.h>
#include <sys/resource.h>

#include <csignal>
#include <cstring>
#include <filesystem>

#include "tests/jobs/dataset_fixture.h"

namespace vabs::jobs {
namespace {

using testing::ReadFile;
using testing::ScratchDir;
using testing::WriteFile;

CheckpointFile Example() {
  CheckpointFile f;
  f.kind = "perception";
  f.config_json = R"({"classes":6,"width":200,"height":88})";
  f.payload = std::string("PK\x03\x04\0\0weights\xff\x00tail", 19);
  return f;
}

bool Mentions(const Status& s, const std::string& what) {
  return s.message().find(what) != std::string::npos;
}

TEST(Checkpoint, RoundTrip) {
  const CheckpointFile f = Example();
  auto got = DecodeCheckpoint(EncodeCheckpoint(f), "m.vck", "perception");
  ASSERT_TRUE(got.ok()) << got.status().ToString();
  EXPECT_EQ(got->kind, f.kind);
  EXPECT_EQ(got->config_json, f.config_json);
  EXPECT_EQ(got->payload, f.payload);
  EXPECT_EQ(got->payload.size(), 19u) << "binary payload with NULs must survive";
  // An empty expected kind accepts any kind; empty fields round-trip too.
  CheckpointFile empty;
  auto e = DecodeCheckpoint(EncodeCheckpoint(empty), "e.vck");
  ASSERT_TRUE(e.ok()) << e.status().ToString();
  EXPECT_TRUE(e->kind.empty() && e->config_json.empty() && e->payload.empty());
}

TEST(Checkpoint, WrongKindIsRefusedNamingBoth) {
  auto got = DecodeCheckpoint(EncodeCheckpoint(Example()), "/store/k/model.vck", "cilrs");
  ASSERT_FALSE(got.ok());
  EXPECT_EQ(got.status().code(), StatusCode::kCorruption);
  EXPECT_TRUE(Mentions(got.status(), "/store/k/model.vck"));
  EXPECT_TRUE(Mentions(got.status(), "\"perception\"")) << got.status().ToString();
  EXPECT_TRUE(Mentions(got.status(), "\"cilrs\"")) << got.status().ToString();
}

TEST(Checkpoint, BadMagicAndWrongVersion) {
  std::string bytes = EncodeCheckpoint(Example());
  std::string magic = bytes;
  magic[3] = 'X';
  auto m = DecodeCheckpoint(magic, "a.vck");
  ASSERT_FALSE(m.ok());
  EXPECT_TRUE(Mentions(m.status(), "bad magic")) << m.status().ToString();
  EXPECT_TRUE(Mentions(m.status(), "a.vck"));

  const uint32_t v = kCheckpointVersion + 7;
  std::memcpy(&bytes[8], &v, 4);
  auto w = DecodeCheckpoint(bytes, "b.vck");
  ASSERT_FALSE(w.ok());
  EXPECT_EQ(w.status().code(), StatusCode::kCorruption);
  EXPECT_TRUE(Mentions(w.status(), "version " + std::to_string(v))) << w.status().ToString();
}

TEST(Checkpoint, EveryTruncationAndEveryFlippedByteIsCorruption) {
  const std::string bytes = EncodeCheckpoint(Example());
  for (size_t n = 0; n < bytes.size(); ++n) {
    auto got = DecodeCheckpoint(bytes.substr(0, n), "t.vck");
    ASSERT_FALSE(got.ok()) << "prefix of " << n << " bytes decoded";
    EXPECT_EQ(got.status().code(), StatusCode::kCorruption) << n;
    EXPECT_TRUE(Mentions(got.status(), "t.vck")) << n;
  }
  EXPECT_FALSE(DecodeCheckpoint(bytes + "x", "t.vck").ok()) << "a trailing byte went unnoticed";
  // The checksum covers kind, config and payload, the header checks the rest: no flip passes.
  for (size_t i = 0; i < bytes.size(); ++i) {
    for (uint8_t bit : {0x01, 0x80}) {
      std::string damaged = bytes;
      damaged[i] ^= bit;
      auto got = DecodeCheckpoint(damaged, "f.vck");
      ASSERT_FALSE(got.ok()) << "byte " << i << " ^ " << int{bit} << " still decoded";
      EXPECT_EQ(got.status().code(), StatusCode::kCorruption) << i;
    }
  }
}

TEST(Checkpoint, FileRoundTripAndMissingOrDamagedFile) {
  ScratchDir dir("checkpoint");
  const std::string path = dir.path() + "/model.vck";
  ASSERT_TRUE(WriteCheckpoint(path, Example()).ok());
  EXPECT_FALSE(std::filesystem::exists(path + ".tmp")) << "the temp file must be renamed";
  auto got = ReadCheckpoint(path, "perception");
  ASSERT_TRUE(got.ok()) << got.status().ToString();
  EXPECT_EQ(got->payload, Example().payload);

  const std::string bytes = ReadFile(path);
  WriteFile(path, bytes.substr(0, bytes.size() - 3));
  auto truncated = ReadCheckpoint(path);
  ASSERT_FALSE(truncated.ok());
  EXPECT_EQ(truncated.status().code(), StatusCode::kCorruption);
  EXPECT_TRUE(Mentions(truncated.status(), path)) << truncated.status().ToString();

  auto missing = ReadCheckpoint(dir.path() + "/absent.vck");
  ASSERT_FALSE(missing.ok());
  EXPECT_EQ(missing.status().code(), StatusCode::kNotFound);
  EXPECT_TRUE(Mentions(missing.status(), "absent.vck"));

  const Status unwritable = WriteCheckpoint(dir.path() + "/no/such/folder/m.vck", Example());
  EXPECT_EQ(unwritable.code(), StatusCode::kUnavailable) << unwritable.ToString();
}

// A full disk (here a file-size limit: writes past it fail as on a full disk) fails the write
// naming the file and its size, and leaves no partial temp file to fill the disk further.
TEST(Checkpoint, AFailedWriteNamesTheFileAndLeavesNoTempFile) {
  ScratchDir dir("checkpoint_full");
  const std::string path = dir.path() + "/policy.ckpt";
  CheckpointFile big = Example();
  big.payload.assign(1 << 20, 'x');
  rlimit old{};
  ASSERT_EQ(getrlimit(RLIMIT_FSIZE, &old), 0);
  const auto old_handler = std::signal(SIGXFSZ, SIG_IGN);  // EFBIG instead of the signal
  rlimit small = old;
  small.rlim_cur = 64 << 10;
  ASSERT_EQ(setrlimit(RLIMIT_FSIZE, &small), 0);
  const Status full = WriteCheckpoint(path, big);
  setrlimit(RLIMIT_FSIZE, &old);
  std::signal(SIGXFSZ, old_handler);
  ASSERT_FALSE(full.ok());
  EXPECT_EQ(full.code(), StatusCode::kUnavailable);
  EXPECT_TRUE(Mentions(full, path)) << full.ToString();
  EXPECT_TRUE(Mentions(full, "disk is full")) << full.ToString();
  EXPECT_FALSE(std::filesystem::exists(path + ".tmp")) << "a partial temp file was left";
  EXPECT_FALSE(std::filesystem::exists(path));
  ASSERT_TRUE(WriteCheckpoint(path, big).ok()) << "writes again once there is room";
}

}  // namespace
}  // namespace vabs::jobs
