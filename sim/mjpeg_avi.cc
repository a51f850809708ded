// MJPEG AVI writer: RIFF 'AVI ' { LIST hdrl { avih, LIST strl { strh, strf } }, LIST movi
// { 00dc... }, idx1 }, little endian throughout.
#include "sim/mjpeg_avi.h"

#include <algorithm>
#include <cmath>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

namespace vabs::sim {
namespace {

void Append(std::vector<uint8_t>& b, const char* fourcc) { b.insert(b.end(), fourcc, fourcc + 4); }
void Append32(std::vector<uint8_t>& b, uint32_t v) {
  for (int i = 0; i < 4; ++i) b.push_back(static_cast<uint8_t>(v >> (8 * i)));
}
void Append16(std::vector<uint8_t>& b, uint16_t v) {
  b.push_back(static_cast<uint8_t>(v));
  b.push_back(static_cast<uint8_t>(v >> 8));
}

}  // namespace

MjpegAviWriter::~MjpegAviWriter() {
  if (file_ != nullptr) std::fclose(file_);
}

Status MjpegAviWriter::Open(const std::string& path, int width, int height, double frame_s) {
  path_ = path;
  file_ = std::fopen(path.c_str(), "wb");
  if (file_ == nullptr) {
    return Status::Unavailable("cannot open " + path +
                               " for writing; check that its folder exists and is writable");
  }
  width_ = width;
  height_ = height;
  us_per_frame_ = static_cast<uint32_t>(std::lround(frame_s * 1e6));
  WriteHeaders(0, 0);
  movi_at_ = std::ftell(file_) - 4;  // the "movi" fourcc: idx1 offsets count from it
  return Check();
}

Status MjpegAviWriter::Write(const uint8_t* bgr, size_t stride) {
  if (file_ == nullptr) return Status::FailedPrecondition("MjpegAviWriter: not open");
  const cv::Mat image(height_, width_, CV_8UC3, const_cast<uint8_t*>(bgr), stride);
  std::vector<uint8_t> jpeg;
  if (!cv::imencode(".jpg", image, jpeg, {cv::IMWRITE_JPEG_QUALITY, 90})) {
    return Status::Internal("JPEG encoding of frame " + std::to_string(index_.size()) + " failed");
  }
  index_.push_back(
      {static_cast<uint32_t>(std::ftell(file_) - movi_at_), static_cast<uint32_t>(jpeg.size())});
  Chunk("00dc", jpeg.data(), jpeg.size());
  max_frame_ = std::max<uint32_t>(max_frame_, static_cast<uint32_t>(jpeg.size()));
  return Check();
}

Status MjpegAviWriter::Close() {
  if (file_ == nullptr) return Status::Ok();
  const long movi_end = std::ftell(file_);
  std::vector<uint8_t> idx;
  for (const auto& [offset, size] : index_) {
    Append(idx, "00dc");
    Append32(idx, 0x10);  // AVIIF_KEYFRAME: every MJPEG frame is one
    Append32(idx, offset);
    Append32(idx, size);
  }
  Chunk("idx1", idx.data(), idx.size());
  const long end = std::ftell(file_);
  std::fseek(file_, 0, SEEK_SET);
  WriteHeaders(static_cast<uint32_t>(end - 8), static_cast<uint32_t>(movi_end - movi_at_));
  Status s = Check();
  if (std::fclose(file_) != 0 && s.ok()) s = Status::Unavailable("cannot finish " + path_);
  file_ = nullptr;
  return s;
}

void MjpegAviWriter::Chunk(const char* fourcc, const uint8_t* data, size_t size) {
  std::vector<uint8_t> head;
  Append(head, fourcc);
  Append32(head, static_cast<uint32_t>(size));
  std::fwrite(head.data(), 1, head.size(), file_);
  std::fwrite(data, 1, size, file_);
  if (size % 2 == 1) std::fputc(0, file_);  // RIFF chunks are word aligned
}

// Sizes are 0 while open and patched by Close().
void MjpegAviWriter::WriteHeaders(uint32_t riff_size, uint32_t movi_size) {
  const uint32_t frames = static_cast<uint32_t>(index_.size());
  std::vector<uint8_t> avih;
  Append32(avih, us_per_frame_);
  Append32(avih, 0);     // max bytes per second (unknown)
  Append32(avih, 0);     // padding granularity
  Append32(avih, 0x10);  // AVIF_HASINDEX
  Append32(avih, frames);
  Append32(avih, 0);           // initial frames
  Append32(avih, 1);           // streams
  Append32(avih, max_frame_);  // suggested buffer size
  Append32(avih, static_cast<uint32_t>(width_));
  Append32(avih, static_cast<uint32_t>(height_));
  for (int i = 0; i < 4; ++i) Append32(avih, 0);
  std::vector<uint8_t> strh;
  Append(strh, "vids");
  Append(strh, "MJPG");
  Append32(strh, 0);              // flags
  Append16(strh, 0);              // priority
  Append16(strh, 0);              // language
  Append32(strh, 0);              // initial frames
  Append32(strh, us_per_frame_);  // scale / rate = seconds per frame
  Append32(strh, 1000000);
  Append32(strh, 0);  // start
  Append32(strh, frames);
  Append32(strh, max_frame_);
  Append32(strh, 0xFFFFFFFFu);  // quality: default
  Append32(strh, 0);            // sample size: varies
  Append16(strh, 0);
  Append16(strh, 0);
  Append16(strh, static_cast<uint16_t>(width_));
  Append16(strh, static_cast<uint16_t>(height_));
  std::vector<uint8_t> strf;  // BITMAPINFOHEADER
  Append32(strf, 40);
  Append32(strf, static_cast<uint32_t>(width_));
  Append32(strf, static_cast<uint32_t>(height_));
  Append16(strf, 1);   // planes
  Append16(strf, 24);  // bits per pixel
  Append(strf, "MJPG");
  Append32(strf, static_cast<uint32_t>(width_ * height_ * 3));
  for (int i = 0; i < 4; ++i) Append32(strf, 0);
  std::vector<uint8_t> strl;
  Append(strl, "strl");
  auto sub = [](std::vector<uint8_t>& into, const char* fourcc, const std::vector<uint8_t>& body) {
    Append(into, fourcc);
    Append32(into, static_cast<uint32_t>(body.size()));
    into.insert(into.end(), body.begin(), body.end());
  };
  sub(strl, "strh", strh);
  sub(strl, "strf", strf);
  std::vector<uint8_t> hdrl;
  Append(hdrl, "hdrl");
  sub(hdrl, "avih", avih);
  sub(hdrl, "LIST", strl);
  std::vector<uint8_t> out;
  Append(out, "RIFF");
  Append32(out, riff_size);
  Append(out, "AVI ");
  sub(out, "LIST", hdrl);
  Append(out, "LIST");
  Append32(out, movi_size);
  Append(out, "movi");
  std::fwrite(out.data(), 1, out.size(), file_);
}

Status MjpegAviWriter::Check() const {
  if (std::ferror(file_) != 0)
    return Status::Unavailable("cannot write " + path_ + " (disk full?)");
  return Status::Ok();
}

}  // namespace vabs::sim
