// Shared helpers of the jobs tests: scratch folders, file I/O and samples with every field set.
#pragma once

#include <gtest/gtest.h>
#include <stdlib.h>

#include <filesystem>
#include <fstream>
#include <string>

#include "jobs/dataset/shard.h"
#include "shared/rng.h"

namespace vabs::jobs::testing {

// A fresh folder under /tmp, removed with everything in it when the object goes.
class ScratchDir {
 public:
  explicit ScratchDir(const std::string& name) {
    std::string tmpl = "/tmp/vabs_" + name + "_XXXXXX";
    path_ = mkdtemp(tmpl.data());
  }
  ~ScratchDir() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  ScratchDir(const ScratchDir&) = delete;
  ScratchDir& operator=(const ScratchDir&) = delete;
  const std::string& path() const { return path_; }

 private:
  std::string path_;
};

inline std::string ReadFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

inline void WriteFile(const std::string& path, const std::string& bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
}

// A sample of `format` whose every field is drawn from `seed` (so two seeds differ everywhere).
inline Sample MakeSample(const DatasetFormat& format, uint64_t seed, int boxes) {
  Rng rng(seed);
  Sample s;
  const size_t px = static_cast<size_t>(format.width) * format.height;
  if (format.has_rgb) {
    s.rgb.resize(px * 3);
    for (auto& v : s.rgb) v = static_cast<uint8_t>(rng.Below(256));
  }
  if (format.has_labels) {
    s.labels.resize(px);
    for (auto& v : s.labels) v = static_cast<uint8_t>(rng.Below(14));
  }
  for (int i = 0; i < boxes; ++i) {
    SampleBox b;
    b.class_id = static_cast<uint8_t>(2 + rng.Below(4));
    b.x0 = static_cast<uint16_t>(rng.Below(8));
    b.y0 = static_cast<uint16_t>(rng.Below(4));
    b.x1 = static_cast<uint16_t>(b.x0 + 1 + rng.Below(8));
    b.y1 = static_cast<uint16_t>(b.y0 + 1 + rng.Below(4));
    b.visible_fraction = static_cast<float>(rng.Uniform());
    s.boxes.push_back(b);
  }
  s.speed_mps = static_cast<float>(rng.Uniform(0, 12));
  s.command = static_cast<uint8_t>(2 + rng.Below(4));
  s.steer = static_cast<float>(rng.Uniform(-1, 1));
  s.throttle = static_cast<float>(rng.Uniform());
  s.brake = static_cast<float>(rng.Uniform());
  s.camera = static_cast<CameraSlot>(rng.Below(3));
  s.weather = static_cast<uint8_t>(rng.Below(15));
  s.episode = static_cast<uint32_t>(rng.NextU64());
  s.step = static_cast<uint32_t>(rng.NextU64());
  return s;
}

inline void ExpectSameSample(const Sample& got, const Sample& want) {
  EXPECT_EQ(got.rgb, want.rgb);
  EXPECT_EQ(got.labels, want.labels);
  ASSERT_EQ(got.boxes.size(), want.boxes.size());
  for (size_t i = 0; i < got.boxes.size(); ++i) {
    EXPECT_EQ(got.boxes[i].class_id, want.boxes[i].class_id) << "box " << i;
    EXPECT_EQ(got.boxes[i].x0, want.boxes[i].x0) << "box " << i;
    EXPECT_EQ(got.boxes[i].y0, want.boxes[i].y0) << "box " << i;
    EXPECT_EQ(got.boxes[i].x1, want.boxes[i].x1) << "box " << i;
    EXPECT_EQ(got.boxes[i].y1, want.boxes[i].y1) << "box " << i;
    EXPECT_EQ(got.boxes[i].visible_fraction, want.boxes[i].visible_fraction) << "box " << i;
  }
  EXPECT_EQ(got.speed_mps, want.speed_mps);
  EXPECT_EQ(got.command, want.command);
  EXPECT_EQ(got.steer, want.steer);
  EXPECT_EQ(got.throttle, want.throttle);
  EXPECT_EQ(got.brake, want.brake);
  EXPECT_EQ(got.camera, want.camera);
  EXPECT_EQ(got.weather, want.weather);
  EXPECT_EQ(got.episode, want.episode);
  EXPECT_EQ(got.step, want.step);
  EXPECT_EQ(got.reason, want.reason);
  EXPECT_EQ(got.lead_gap_m, want.lead_gap_m);
  EXPECT_EQ(got.target_speed_mps, want.target_speed_mps);
}

}  // namespace vabs::jobs::testing
