// Placeholder implementations until the owning issue lands.
#include "sim/commands.h"

#include <cstdio>

namespace vabs::sim {

int RunSimCommand(int argc, char** argv) {
  std::fprintf(stderr, "vabs sim: not built yet\n");
  return 1;
}

}  // namespace vabs::sim
