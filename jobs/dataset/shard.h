// The dataset format of the learning jobs (docs/design.md): a dataset is a folder of shards plus an
// index. A shard holds up to a few hundred samples (camera images with their labels and
// measurements), zstd-compressed, behind a magic, a version and a SHA-256 of the payload, so a
// corrupt or truncated shard is reported as Corruption with its path. Readers hold one shard at
// a time: a paper-scale dataset (≈ 10 h of driving, 3 cameras) never has to fit in memory.
// No torch here: the simulator-side jobs (collect) and the tools use it too.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "shared/status.h"

namespace vabs::jobs {

// A 2D box of a thing (vehicle, pedestrian, green or red light) in a sample's image.
struct SampleBox {
  uint8_t class_id = 0;        // sim label id (kVehicle, kPedestrian, kGreenLight, kRedLight)
  uint16_t x0 = 0, y0 = 0, x1 = 0, y1 = 0;  // half-open pixel bounds
  float visible_fraction = 0;
};

enum class CameraSlot : uint8_t { kCentre = 0, kLeft = 1, kRight = 2 };

// One camera image of one step with what the policy and perception learn from.
struct Sample {
  std::vector<uint8_t> rgb;     // [H][W][3] RGB, or empty when the dataset has no RGB
  std::vector<uint8_t> labels;  // [H][W] class ids (14-class ground truth, or an abstraction's
                                // reduced ids with 255 = outside the class set); may be empty
  std::vector<SampleBox> boxes;
  float speed_mps = 0;
  uint8_t command = 2;          // CARLA code: 2 follow, 3 left, 4 right, 5 straight (0 → 2)
  float steer = 0, throttle = 0, brake = 0;  // the clean expert controls (side cameras corrected)
  CameraSlot camera = CameraSlot::kCentre;
  uint8_t weather = 0;
  uint32_t episode = 0;         // index of the episode within its dataset
  uint32_t step = 0;            // step within the episode
  // What the expert reacted to (sim::ExpertReason), and the bumper-to-bumper gap to the vehicle
  // it follows (m; < 0: none within its 40 m look-ahead). Version 1 shards: 255 and -1.
  uint8_t reason = kReasonUnknown;
  float lead_gap_m = -1;
  // The expert's target speed (m/s): what its speed controller drove toward. < 0: unknown
  // (shards before version 3).
  float target_speed_mps = -1;
  static constexpr uint8_t kReasonUnknown = 255;
};

// What every sample of a dataset carries.
struct DatasetFormat {
  int width = 200, height = 88;
  bool has_rgb = true;
  bool has_labels = true;
  // What the labels mean: "gt14" (the simulator's 14 classes) or an abstraction's class count
  // ("reduced:6"); free text checked by the consumers.
  std::string labels_kind = "gt14";
};

inline constexpr char kShardMagic[8] = {'V', 'A', 'B', 'S', 'S', 'H', 'R', 'D'};
// Version 2 added Sample::reason and lead_gap_m, version 3 target_speed_mps; versions 1 and 2
// are still read.
inline constexpr uint32_t kShardVersion = 3;
inline constexpr uint32_t kOldestShardVersion = 1;

// Encodes samples into one shard's bytes / decodes them back. Decode returns Corruption naming
// `source` on a bad magic, an unknown version, a bad checksum, truncation or a sample that does
// not match the header's format; never crashes on any input.
std::string EncodeShard(const DatasetFormat& format, const std::vector<Sample>& samples,
                        int zstd_level = 3);
Result<std::vector<Sample>> DecodeShard(const std::string& bytes, const std::string& source,
                                        DatasetFormat* format = nullptr);

// Writes a dataset folder: shard-00000.vds, … and index.json (written last, by rename).
class DatasetWriter {
 public:
  DatasetWriter(std::string dir, DatasetFormat format, int samples_per_shard = 256);
  // Buffers the sample; writes a shard when full. InvalidArgument if its sizes do not match
  // the format; Unavailable on I/O errors.
  Status Add(Sample sample);
  // Flushes the last shard and writes the index. The writer must not be used afterwards.
  Status Finish();
  int64_t samples() const { return total_; }
  int64_t bytes_written() const { return bytes_; }

 private:
  Status Flush();
  std::string dir_;
  DatasetFormat format_;
  int per_shard_;
  std::vector<Sample> pending_;
  std::vector<std::pair<std::string, int64_t>> shards_;  // file, samples
  int64_t total_ = 0, bytes_ = 0;
};

// Reads a dataset folder written by DatasetWriter, one shard at a time.
class DatasetReader {
 public:
  // NotFound if `dir` has no index.json; Corruption (naming the file) if it does not parse.
  static Result<DatasetReader> Open(const std::string& dir);

  const DatasetFormat& format() const { return format_; }
  int num_shards() const { return static_cast<int>(shards_.size()); }
  int64_t shard_size(int i) const { return shards_[i].second; }
  int64_t num_samples() const { return total_; }
  const std::string& dir() const { return dir_; }
  // Reads and verifies shard i. Corruption naming its path on any damage, including a sample
  // count different from the index.
  Result<std::vector<Sample>> ReadShard(int i) const;

 private:
  std::string dir_;
  DatasetFormat format_;
  std::vector<std::pair<std::string, int64_t>> shards_;
  int64_t total_ = 0;
};

}  // namespace vabs::jobs
