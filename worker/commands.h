// Subcommands of the vabs binary owned by worker/: the worker process
#pragma once

namespace vabs::worker {

// `vabs worker ...`: returns the process exit code (0 ok, 2 bad usage or input, 1 failure).
int RunWorkerCommand(int argc, char** argv);

}  // namespace vabs::worker
