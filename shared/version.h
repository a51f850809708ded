// Build identity: recorded by every job result (DESIGN §2, "the code version it ran").
#pragma once

namespace vabs {

// `git describe --always --dirty` of the tree at configure time, or "unknown".
const char* CodeVersion();
// Absolute path of the source tree (for data files such as towns.json in tests and tools).
const char* SourceDir();

}  // namespace vabs
