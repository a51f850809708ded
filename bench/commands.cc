// Placeholder implementations until the owning issue lands.
#include "bench/commands.h"

#include <cstdio>

namespace vabs::bench {

int RunBenchCommand(int argc, char** argv) {
  std::fprintf(stderr, "vabs bench: not built yet\n");
  return 1;
}

}  // namespace vabs::bench
