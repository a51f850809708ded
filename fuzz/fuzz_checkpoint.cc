// libFuzzer: the model-file envelope (jobs/models/checkpoint.h DecodeCheckpoint), which reads
// every trained network a job loads. The first byte picks how the rest is used:
//   0  the bytes as a model file, unchanged (magic, version, lengths, checksum);
//   1  the same with the checksum made right, so that the fuzzer explores the length fields
//      behind it.
// Any input: Corruption naming the source, or a file that re-encodes to exactly its bytes.
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <string>

#include "jobs/models/checkpoint.h"
#include "shared/hash.h"

namespace {

constexpr char kSource[] = "fuzz.vck";

// Recomputes the checksum over (kind, config, payload) as the header's lengths place them.
bool Reseal(std::string* bytes) {
  size_t pos = 12;  // magic, version
  uint16_t kind_len = 0;
  uint32_t config_len = 0;
  if (bytes->size() < pos + 2) return false;
  std::memcpy(&kind_len, bytes->data() + pos, 2);
  pos += 2;
  const size_t kind_at = pos;
  pos += kind_len;
  if (bytes->size() < pos + 4) return false;
  std::memcpy(&config_len, bytes->data() + pos, 4);
  pos += 4;
  const size_t config_at = pos;
  pos += config_len;
  if (bytes->size() < pos + 8 + 32) return false;
  pos += 8;
  const size_t digest_at = pos;
  vabs::Sha256 h;
  h.UpdateU64(kind_len);
  h.Update(bytes->data() + kind_at, kind_len);
  h.UpdateU64(config_len);
  h.Update(bytes->data() + config_at, config_len);
  h.Update(bytes->data() + digest_at + 32, bytes->size() - digest_at - 32);
  const auto d = h.Digest();
  std::memcpy(bytes->data() + digest_at, d.data(), 32);
  return true;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size == 0) return 0;
  std::string bytes(reinterpret_cast<const char*>(data) + 1, size - 1);
  if (data[0] % 2 == 1 && !Reseal(&bytes)) return 0;
  auto file = vabs::jobs::DecodeCheckpoint(bytes, kSource);
  if (!file.ok()) {
    VABS_CHECK(file.status().code() == vabs::StatusCode::kCorruption);
    VABS_CHECK(file.status().message().find(kSource) != std::string::npos);
    return 0;
  }
  // The envelope is canonical: what decodes re-encodes to the same bytes.
  VABS_CHECK(vabs::jobs::EncodeCheckpoint(*file) == bytes);
  auto kind = vabs::jobs::DecodeCheckpoint(bytes, kSource, file->kind + "x");
  VABS_CHECK(!kind.ok() && kind.status().code() == vabs::StatusCode::kCorruption);
  return 0;
}
