// Placeholder implementations until the owning issue lands.
#include "results/commands.h"

#include <cstdio>

namespace vabs::results {

int RunReportCommand(int argc, char** argv) {
  std::fprintf(stderr, "vabs report: not built yet\n");
  return 1;
}

int RunDashboardCommand(int argc, char** argv) {
  std::fprintf(stderr, "vabs dashboard: not built yet\n");
  return 1;
}

}  // namespace vabs::results
