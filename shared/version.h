// Build identity: recorded by every job result (the code version it ran) and printed by
// `vabs --version`.
#pragma once

namespace vabs {

// `git describe --always --dirty` of the tree at configure time, or "unknown".
const char* CodeVersion();
// The release version of the project (CMake's PROJECT_VERSION), e.g. "0.1.0".
const char* ProductVersion();
// Absolute path of the source tree (for data files such as towns.json in tests and tools).
const char* SourceDir();

}  // namespace vabs
