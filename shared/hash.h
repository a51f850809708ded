// SHA-256 content hashing: job keys, artifact manifests, state hashes.
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <string_view>

namespace vabs {

// Incremental SHA-256 (FIPS 180-4). Not thread safe.
class Sha256 {
 public:
  Sha256();
  void Update(const void* data, size_t size);
  void Update(std::string_view s) { Update(s.data(), s.size()); }
  // Appends a value's bytes in little-endian order (for hashing POD state).
  void UpdateU64(uint64_t v);
  void UpdateDouble(double v);
  // Finishes; the object must not be updated afterwards.
  std::array<uint8_t, 32> Digest();
  std::string HexDigest();

 private:
  void Block(const uint8_t* p);
  uint32_t h_[8];
  uint8_t buf_[64];
  size_t buf_len_ = 0;
  uint64_t total_ = 0;
};

std::string Sha256Hex(std::string_view data);
std::string ToHex(const uint8_t* data, size_t size);

}  // namespace vabs
