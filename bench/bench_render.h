// `vabs bench render`: camera frames per second (RGB + labels + depth + boxes), one thread.
#pragma once

namespace vabs::bench {

// Prints one JSON line: {"bench":"render","town":…,"density":…,"frames_per_s":…, …}.
// Returns the process exit code.
int RunBenchRender(int argc, char** argv);

}  // namespace vabs::bench
