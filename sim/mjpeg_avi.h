// An MJPEG AVI written frame by frame (what `vabs sim video` writes), playable by ffmpeg, VLC
// and OpenCV. Each frame is a JPEG from libjpeg, stored whole in a RIFF AVI with an idx1 index.
//
// Why not cv::VideoWriter with CAP_OPENCV_MJPEG: OpenCV 4.6's own MJPEG encoder (Debian
// bookworm) drops the last 4 bytes of a frame whose entropy-coded data ends on a 32-bit
// boundary, about one frame in 32, which decoders report as "Corrupt JPEG data: premature end
// of data segment" (fixed upstream in OpenCV 4.9, opencv/opencv#24209).
#pragma once

#include <cstdint>
#include <cstdio>
#include <string>
#include <utility>
#include <vector>

#include "shared/status.h"

namespace vabs::sim {

class MjpegAviWriter {
 public:
  MjpegAviWriter() = default;
  MjpegAviWriter(const MjpegAviWriter&) = delete;
  MjpegAviWriter& operator=(const MjpegAviWriter&) = delete;
  ~MjpegAviWriter();  // closes the file without its index if Close() was not called

  // Creates `path` for frames of width x height, one every `frame_s` seconds. Unavailable
  // (naming the path) if it cannot be created.
  [[nodiscard]] Status Open(const std::string& path, int width, int height, double frame_s);
  // Appends one frame: 8-bit BGR, `height` rows of `stride` bytes (>= 3 * width).
  [[nodiscard]] Status Write(const uint8_t* bgr, size_t stride);
  // Writes the index and patches the headers' sizes and frame count. Idempotent.
  [[nodiscard]] Status Close();

  int64_t frames() const { return static_cast<int64_t>(index_.size()); }

 private:
  void Chunk(const char* fourcc, const uint8_t* data, size_t size);
  void WriteHeaders(uint32_t riff_size, uint32_t movi_size);
  Status Check() const;

  std::string path_;
  std::FILE* file_ = nullptr;
  int width_ = 0, height_ = 0;
  uint32_t us_per_frame_ = 100000, max_frame_ = 0;
  long movi_at_ = 0;                                  // the "movi" fourcc: idx1 counts from it
  std::vector<std::pair<uint32_t, uint32_t>> index_;  // (offset from "movi", size) per frame
};

}  // namespace vabs::sim
