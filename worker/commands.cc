// Placeholder implementations until the owning issue lands.
#include "worker/commands.h"

#include <cstdio>

namespace vabs::worker {

int RunWorkerCommand(int argc, char** argv) {
  std::fprintf(stderr, "vabs worker: not built yet\n");
  return 1;
}

}  // namespace vabs::worker
