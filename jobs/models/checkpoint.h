// The model file envelope of every trained network (policy and perception checkpoints):
//   magic "VABSCKPT" | u32 version | u16 kind length | kind ("cilrs", "perception", ...) |
//   u32 config length | config (JSON text) | u64 payload length | sha256(kind, config, payload) |
//   payload (a torch archive: weights, and optimizer state in a resumable checkpoint)
// Decoding checks all of it and returns Corruption naming the file on any damage. No torch.
#pragma once

#include <cstdint>
#include <string>

#include "shared/status.h"

namespace vabs::jobs {

inline constexpr char kCheckpointMagic[8] = {'V', 'A', 'B', 'S', 'C', 'K', 'P', 'T'};
inline constexpr uint32_t kCheckpointVersion = 1;

struct CheckpointFile {
  std::string kind;
  std::string config_json;
  std::string payload;
};

std::string EncodeCheckpoint(const CheckpointFile& file);
// `expected_kind` empty accepts any kind.
Result<CheckpointFile> DecodeCheckpoint(const std::string& bytes, const std::string& source,
                                        const std::string& expected_kind = "");

// Written to a temp name and renamed. Unavailable on I/O errors.
Status WriteCheckpoint(const std::string& path, const CheckpointFile& file);
// NotFound if missing; Corruption as DecodeCheckpoint.
Result<CheckpointFile> ReadCheckpoint(const std::string& path,
                                      const std::string& expected_kind = "");

}  // namespace vabs::jobs
