// Subcommands of the vabs binary owned by bench/: benchmarks printing JSON lines
#pragma once

namespace vabs::bench {

// `vabs bench ...`: returns the process exit code (0 ok, 2 bad usage or input, 1 failure).
int RunBenchCommand(int argc, char** argv);

}  // namespace vabs::bench
