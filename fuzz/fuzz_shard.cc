// libFuzzer: the dataset shard decoder (jobs/dataset/shard.h DecodeShard), which reads every
// shard a job gets from the artifact store. The first byte picks how the rest is used:
//   0  the bytes as a shard file, unchanged (header parsing, magic, version, sizes, checksum);
//   1  the same with the payload size and the checksum made right, so that the fuzzer gets past
//      the SHA-256 into the zstd frame and the size checks;
//   2  a small format (width, height, rgb, labels, count from the next bytes) and the rest as
//      the uncompressed sample records, compressed and sealed here: the sample parser itself.
// Any input: Corruption naming the source, or samples that re-encode and decode to themselves.
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <string>

#include <zstd.h>

#include "jobs/dataset/shard.h"
#include "shared/hash.h"

namespace {

using vabs::jobs::DatasetFormat;
using vabs::jobs::Sample;

constexpr char kSource[] = "fuzz.vds";
// Offset of the labels_kind text: magic 8, version 4, width 4, height 4, two flags, u16 length.
constexpr size_t kKindOffset = 24;

template <typename T>
void Put(std::string* out, size_t at, T v) {
  std::memcpy(out->data() + at, &v, sizeof(T));
}

// Fixes the payload size and the checksum of a shard-shaped input. False if too short.
bool Reseal(std::string* bytes) {
  if (bytes->size() < kKindOffset) return false;
  uint16_t kind_len = 0;
  std::memcpy(&kind_len, bytes->data() + kKindOffset - 2, 2);
  const size_t digest_at = kKindOffset + kind_len + 4 + 8 + 8;
  if (bytes->size() < digest_at + 32) return false;
  // The harness, not the decoder, bounds what a sealed frame may claim to decompress to: past
  // the checksum the decoder trusts the sizes (up to 16 GiB), which only a writer bug or a
  // deliberately forged file could produce; 4 MiB keeps the runs fast.
  uint64_t raw_size = 0;
  std::memcpy(&raw_size, bytes->data() + digest_at - 16, 8);
  if (raw_size > (uint64_t{4} << 20)) return false;
  Put<uint64_t>(bytes, digest_at - 8, bytes->size() - digest_at - 32);
  vabs::Sha256 h;
  h.Update(bytes->data() + digest_at + 32, bytes->size() - digest_at - 32);
  const auto d = h.Digest();
  std::memcpy(bytes->data() + digest_at, d.data(), 32);
  return true;
}

// Builds a sealed shard around raw sample records.
std::string Seal(const uint8_t* data, size_t size) {
  if (size < 4) return {};
  DatasetFormat f;
  f.width = 1 + data[0] % 16;
  f.height = 1 + data[1] % 8;
  f.has_rgb = data[2] & 1;
  f.has_labels = data[2] & 2;
  const uint32_t count = 1 + data[3] % 4;
  const std::string raw(reinterpret_cast<const char*>(data) + 4, size - 4);
  std::string payload(ZSTD_compressBound(raw.size()), '\0');
  const size_t n = ZSTD_compress(payload.data(), payload.size(), raw.data(), raw.size(), 1);
  VABS_CHECK(!ZSTD_isError(n));
  payload.resize(n);
  // The header as EncodeShard writes it for the format, with our count and raw size.
  std::string out = vabs::jobs::EncodeShard(f, {});
  const size_t header = kKindOffset + f.labels_kind.size() + 4 + 8 + 8 + 32;
  out.resize(header);
  Put<uint32_t>(&out, header - 52, count);
  Put<uint64_t>(&out, header - 48, raw.size());
  out += payload;
  Reseal(&out);
  return out;
}

void CheckRoundTrip(const std::vector<Sample>& samples, const DatasetFormat& f) {
  const std::string again = vabs::jobs::EncodeShard(f, samples, /*zstd_level=*/1);
  DatasetFormat f2;
  auto decoded = vabs::jobs::DecodeShard(again, kSource, &f2);
  VABS_CHECK(decoded.ok());
  VABS_CHECK(decoded->size() == samples.size());
  VABS_CHECK(f2.width == f.width && f2.height == f.height && f2.has_rgb == f.has_rgb &&
             f2.has_labels == f.has_labels && f2.labels_kind == f.labels_kind);
  for (size_t i = 0; i < samples.size(); ++i) {
    const Sample& a = samples[i];
    const Sample& b = (*decoded)[i];
    VABS_CHECK(a.rgb == b.rgb && a.labels == b.labels && a.boxes.size() == b.boxes.size());
    VABS_CHECK(a.episode == b.episode && a.step == b.step && a.camera == b.camera &&
               a.command == b.command && a.weather == b.weather);
    // Floats compared bitwise: a NaN read from the bytes must come back as the same NaN.
    VABS_CHECK(std::memcmp(&a.steer, &b.steer, 4) == 0 &&
               std::memcmp(&a.speed_mps, &b.speed_mps, 4) == 0);
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size == 0) return 0;
  std::string bytes;
  switch (data[0] % 3) {
    case 0:
      bytes.assign(reinterpret_cast<const char*>(data) + 1, size - 1);
      break;
    case 1:
      bytes.assign(reinterpret_cast<const char*>(data) + 1, size - 1);
      if (!Reseal(&bytes)) return 0;
      break;
    default:
      bytes = Seal(data + 1, size - 1);
      if (bytes.empty()) return 0;
      break;
  }
  DatasetFormat f;
  auto samples = vabs::jobs::DecodeShard(bytes, kSource, &f);
  if (!samples.ok()) {
    VABS_CHECK(samples.status().code() == vabs::StatusCode::kCorruption);
    VABS_CHECK(samples.status().message().find(kSource) != std::string::npos);
    return 0;
  }
  CheckRoundTrip(*samples, f);
  return 0;
}
