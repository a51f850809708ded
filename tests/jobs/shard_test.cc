// Dataset shards (jobs/dataset/shard.h): every field round-trips, and every kind of damage is
// reported as Corruption naming the file.
#include "jobs/dataset/shard.h"

#include <gtest/gtest.h>

#include <cstring>
#include <filesystem>
#include <fstream>

#include "shared/rng.h"
#include "tests/jobs/dataset_fixture.h"

namespace vabs::jobs {
namespace {

namespace fs = std::filesystem;
using testing::ExpectSameSample;
using testing::MakeSample;
using testing::ReadFile;
using testing::ScratchDir;
using testing::WriteFile;

DatasetFormat SmallFormat() {
  DatasetFormat f;
  f.width = 16;
  f.height = 8;
  f.labels_kind = "gt14";
  return f;
}

bool Mentions(const Status& s, const std::string& what) {
  return s.message().find(what) != std::string::npos;
}

TEST(Shard, EncodeDecodeRoundTripsEveryField) {
  const DatasetFormat f = SmallFormat();
  std::vector<Sample> samples;
  for (int i = 0; i < 5; ++i) samples.push_back(MakeSample(f, /*seed=*/100 + i, /*boxes=*/i));
  samples[2].camera = CameraSlot::kLeft;
  samples[3].camera = CameraSlot::kRight;
  samples[1].reason = 3;
  samples[1].lead_gap_m = 12.25f;
  samples[1].target_speed_mps = 4.5f;
  const std::string bytes = EncodeShard(f, samples);
  DatasetFormat got_format;
  auto got = DecodeShard(bytes, "mem.vds", &got_format);
  ASSERT_TRUE(got.ok()) << got.status().ToString();
  EXPECT_EQ(got_format.width, 16);
  EXPECT_EQ(got_format.height, 8);
  EXPECT_TRUE(got_format.has_rgb);
  EXPECT_TRUE(got_format.has_labels);
  EXPECT_EQ(got_format.labels_kind, "gt14");
  ASSERT_EQ(got->size(), samples.size());
  for (size_t i = 0; i < samples.size(); ++i) ExpectSameSample((*got)[i], samples[i]);
}

TEST(Shard, FormatsWithoutRgbOrLabelsRoundTrip) {
  for (const auto& [rgb, labels] : {std::pair{false, true}, {true, false}, {false, false}}) {
    DatasetFormat f = SmallFormat();
    f.has_rgb = rgb;
    f.has_labels = labels;
    f.labels_kind = "reduced:6";
    std::vector<Sample> samples = {MakeSample(f, 1, 3), MakeSample(f, 2, 0)};
    DatasetFormat got_format;
    auto got = DecodeShard(EncodeShard(f, samples), "mem.vds", &got_format);
    ASSERT_TRUE(got.ok()) << got.status().ToString();
    EXPECT_EQ(got_format.has_rgb, rgb);
    EXPECT_EQ(got_format.has_labels, labels);
    EXPECT_EQ(got_format.labels_kind, "reduced:6");
    ASSERT_EQ(got->size(), 2u);
    ExpectSameSample((*got)[0], samples[0]);
    ExpectSameSample((*got)[1], samples[1]);
  }
}

TEST(Shard, LabelImagesCompress) {
  // A realistic label image is mostly large flat regions: zstd must shrink it many times.
  DatasetFormat f;
  f.width = 200;
  f.height = 88;
  f.has_rgb = false;
  std::vector<Sample> samples(16);
  for (auto& s : samples) {
    s.labels.assign(200 * 88, 13);
    for (int y = 50; y < 88; ++y) std::memset(&s.labels[y * 200], 0, 200);
  }
  const std::string bytes = EncodeShard(f, samples);
  EXPECT_LT(bytes.size() * 20, samples.size() * 200 * 88) << bytes.size();
}

TEST(Shard, BadMagicIsCorruptionNamingTheSource) {
  std::string bytes = EncodeShard(SmallFormat(), {MakeSample(SmallFormat(), 1, 1)});
  bytes[0] = 'X';
  auto got = DecodeShard(bytes, "/data/shard-00007.vds");
  ASSERT_FALSE(got.ok());
  EXPECT_EQ(got.status().code(), StatusCode::kCorruption);
  EXPECT_TRUE(Mentions(got.status(), "/data/shard-00007.vds")) << got.status().ToString();
  EXPECT_TRUE(Mentions(got.status(), "bad magic")) << got.status().ToString();
}

TEST(Shard, WrongVersionIsCorruptionSayingBothVersions) {
  std::string bytes = EncodeShard(SmallFormat(), {MakeSample(SmallFormat(), 1, 1)});
  const uint32_t future = kShardVersion + 1;
  std::memcpy(&bytes[8], &future, 4);
  auto got = DecodeShard(bytes, "s.vds");
  ASSERT_FALSE(got.ok());
  EXPECT_EQ(got.status().code(), StatusCode::kCorruption);
  EXPECT_TRUE(Mentions(got.status(), "s.vds"));
  EXPECT_TRUE(Mentions(got.status(), "version " + std::to_string(future)))
      << got.status().ToString();
}

TEST(Shard, VersionOneShardsAreStillRead) {
  // fuzz/corpus/fuzz_shard/sealed_valid is the fuzz target's mode byte and a version 1 shard:
  // no reason, no lead gap, no target speed.
  const std::string path = std::string(VABS_SOURCE_DIR) + "/fuzz/corpus/fuzz_shard/sealed_valid";
  const std::string bytes = ReadFile(path).substr(1);
  ASSERT_GE(bytes.size(), 12u) << path;
  uint32_t version = 0;
  std::memcpy(&version, &bytes[8], 4);
  ASSERT_EQ(version, 1u);
  auto got = DecodeShard(bytes, path);
  ASSERT_TRUE(got.ok()) << got.status().ToString();
  ASSERT_FALSE(got->empty());
  for (const Sample& s : *got) {
    EXPECT_EQ(s.reason, Sample::kReasonUnknown);
    EXPECT_LT(s.lead_gap_m, 0.0f);
    EXPECT_LT(s.target_speed_mps, 0.0f);
  }
}

TEST(Shard, EveryTruncationIsCorruption) {
  const std::string bytes =
      EncodeShard(SmallFormat(), {MakeSample(SmallFormat(), 1, 2), MakeSample(SmallFormat(), 2, 0)});
  for (size_t n = 0; n < bytes.size(); ++n) {
    auto got = DecodeShard(bytes.substr(0, n), "t.vds");
    ASSERT_FALSE(got.ok()) << "prefix of " << n << " bytes decoded";
    EXPECT_EQ(got.status().code(), StatusCode::kCorruption) << n;
    EXPECT_TRUE(Mentions(got.status(), "t.vds")) << n;
  }
  EXPECT_FALSE(DecodeShard(bytes + "x", "t.vds").ok()) << "a trailing byte went unnoticed";
}

TEST(Shard, EveryFlippedByteIsCorruption) {
  const std::string bytes = EncodeShard(SmallFormat(), {MakeSample(SmallFormat(), 1, 2)});
  for (size_t i = 0; i < bytes.size(); ++i) {
    std::string damaged = bytes;
    damaged[i] ^= 0x20;
    auto got = DecodeShard(damaged, "f.vds");
    // A flip in labels_kind's text is the one change the checksum (of the payload) cannot see;
    // it must still decode to the same samples, never crash.
    if (got.ok()) {
      EXPECT_GE(i, 24u) << "byte " << i;
      EXPECT_LT(i, 24u + 4) << "byte " << i << " flipped and the shard still decoded";
      continue;
    }
    EXPECT_EQ(got.status().code(), StatusCode::kCorruption) << i;
    EXPECT_TRUE(Mentions(got.status(), "f.vds")) << i;
  }
}

TEST(DatasetWriterReader, RoundTripAcrossShards) {
  ScratchDir dir("dataset_roundtrip");
  const DatasetFormat f = SmallFormat();
  DatasetWriter writer(dir.path() + "/control", f, /*samples_per_shard=*/3);
  std::vector<Sample> written;
  for (int i = 0; i < 8; ++i) {
    written.push_back(MakeSample(f, 7 + i, i % 3));
    ASSERT_TRUE(writer.Add(written.back()).ok());
  }
  ASSERT_TRUE(writer.Finish().ok());
  EXPECT_EQ(writer.samples(), 8);
  EXPECT_GT(writer.bytes_written(), 0);

  auto reader = DatasetReader::Open(dir.path() + "/control");
  ASSERT_TRUE(reader.ok()) << reader.status().ToString();
  EXPECT_EQ(reader->num_shards(), 3);
  EXPECT_EQ(reader->num_samples(), 8);
  EXPECT_EQ(reader->shard_size(0), 3);
  EXPECT_EQ(reader->shard_size(2), 2);
  EXPECT_EQ(reader->format().width, 16);
  EXPECT_EQ(reader->format().labels_kind, "gt14");
  size_t next = 0;
  for (int i = 0; i < reader->num_shards(); ++i) {
    auto shard = reader->ReadShard(i);
    ASSERT_TRUE(shard.ok()) << shard.status().ToString();
    for (const auto& s : *shard) ExpectSameSample(s, written[next++]);
  }
  EXPECT_EQ(next, written.size());
}

TEST(DatasetWriterReader, SampleOfTheWrongSizeIsRefused) {
  ScratchDir dir("dataset_wrong_size");
  DatasetWriter writer(dir.path(), SmallFormat());
  Sample s = MakeSample(SmallFormat(), 1, 0);
  s.rgb.pop_back();
  const Status st = writer.Add(s);
  EXPECT_EQ(st.code(), StatusCode::kInvalidArgument);
  EXPECT_TRUE(Mentions(st, "rgb")) << st.ToString();
}

class DamagedDataset : public ::testing::Test {
 protected:
  void SetUp() override {
    DatasetWriter writer(dir_.path(), SmallFormat(), 2);
    for (int i = 0; i < 4; ++i) ASSERT_TRUE(writer.Add(MakeSample(SmallFormat(), i, 1)).ok());
    ASSERT_TRUE(writer.Finish().ok());
    shard1_ = dir_.path() + "/shard-00001.vds";
    ASSERT_TRUE(fs::exists(shard1_));
  }
  void ExpectShard1Corrupt(const std::string& what) {
    auto reader = DatasetReader::Open(dir_.path());
    ASSERT_TRUE(reader.ok()) << reader.status().ToString();
    EXPECT_TRUE(reader->ReadShard(0).ok()) << "an undamaged shard must still read";
    auto got = reader->ReadShard(1);
    ASSERT_FALSE(got.ok()) << what;
    EXPECT_EQ(got.status().code(), StatusCode::kCorruption) << what;
    EXPECT_TRUE(Mentions(got.status(), shard1_)) << what << ": " << got.status().ToString();
  }
  ScratchDir dir_{"dataset_damaged"};
  std::string shard1_;
};

TEST_F(DamagedDataset, FlippedPayloadByte) {
  std::string bytes = ReadFile(shard1_);
  bytes[bytes.size() - 5] ^= 0x01;
  WriteFile(shard1_, bytes);
  ExpectShard1Corrupt("flipped payload byte");
}

TEST_F(DamagedDataset, TruncatedFile) {
  const std::string bytes = ReadFile(shard1_);
  WriteFile(shard1_, bytes.substr(0, bytes.size() / 2));
  ExpectShard1Corrupt("truncated");
}

TEST_F(DamagedDataset, EmptyFile) {
  WriteFile(shard1_, "");
  ExpectShard1Corrupt("empty");
}

TEST_F(DamagedDataset, BadMagic) {
  std::string bytes = ReadFile(shard1_);
  std::memcpy(bytes.data(), "NOTASHRD", 8);
  WriteFile(shard1_, bytes);
  ExpectShard1Corrupt("bad magic");
}

TEST_F(DamagedDataset, WrongVersion) {
  std::string bytes = ReadFile(shard1_);
  const uint32_t v = 99;
  std::memcpy(&bytes[8], &v, 4);
  WriteFile(shard1_, bytes);
  ExpectShard1Corrupt("wrong version");
}

TEST_F(DamagedDataset, MissingShard) {
  fs::remove(shard1_);
  ExpectShard1Corrupt("missing");
}

TEST_F(DamagedDataset, ShardSwappedForAnotherWithADifferentCount) {
  // A valid shard, but not the one the index describes (3 samples where the index says 2).
  WriteFile(shard1_, EncodeShard(SmallFormat(), {MakeSample(SmallFormat(), 1, 0),
                                                 MakeSample(SmallFormat(), 2, 0),
                                                 MakeSample(SmallFormat(), 3, 0)}));
  ExpectShard1Corrupt("count differs from the index");
}

TEST_F(DamagedDataset, MissingOrGarbageIndex) {
  const std::string index = dir_.path() + "/index.json";
  WriteFile(index, "{\"format\": \"vabs-dataset\", \"vers");
  auto garbage = DatasetReader::Open(dir_.path());
  ASSERT_FALSE(garbage.ok());
  EXPECT_EQ(garbage.status().code(), StatusCode::kCorruption);
  EXPECT_TRUE(Mentions(garbage.status(), index)) << garbage.status().ToString();

  fs::remove(index);
  auto missing = DatasetReader::Open(dir_.path());
  ASSERT_FALSE(missing.ok());
  EXPECT_EQ(missing.status().code(), StatusCode::kNotFound);
  EXPECT_TRUE(Mentions(missing.status(), index)) << missing.status().ToString();
}

TEST_F(DamagedDataset, IndexNamingAFileOutsideTheFolderIsRefused) {
  const std::string index = dir_.path() + "/index.json";
  std::string text = ReadFile(index);
  const auto at = text.find("shard-00001.vds");
  ASSERT_NE(at, std::string::npos);
  text.replace(at, std::strlen("shard-00001.vds"), "../../etc/passwd");
  WriteFile(index, text);
  auto got = DatasetReader::Open(dir_.path());
  ASSERT_FALSE(got.ok());
  EXPECT_EQ(got.status().code(), StatusCode::kCorruption);
  EXPECT_TRUE(Mentions(got.status(), "leaves the folder")) << got.status().ToString();
}

}  // namespace
}  // namespace vabs::jobs
