// `vabs bench sim`: world steps per second (no camera, one thread) per NoCrash density.
#pragma once

namespace vabs::bench {

// Prints one JSON line per density: {"bench":"sim","town":…,"density":…,"steps_per_s":…}.
// Returns the process exit code.
int RunBenchSim(int argc, char** argv);

}  // namespace vabs::bench
