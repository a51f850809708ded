// Subcommands of the vabs binary owned by sim/: the simulator's tools (episode, nocrash, map, render, video)
#pragma once

namespace vabs::sim {

// `vabs sim ...`: returns the process exit code (0 ok, 2 bad usage or input, 1 failure).
int RunSimCommand(int argc, char** argv);

}  // namespace vabs::sim
