// Placeholder implementations until the owning issue lands.
#include "coordinator/commands.h"

#include <cstdio>

namespace vabs::coordinator {

int RunLocalCommand(int argc, char** argv) {
  std::fprintf(stderr, "vabs local: not built yet\n");
  return 1;
}

int RunCoordinatorCommand(int argc, char** argv) {
  std::fprintf(stderr, "vabs coordinator: not built yet\n");
  return 1;
}

int RunStatusCommand(int argc, char** argv) {
  std::fprintf(stderr, "vabs status: not built yet\n");
  return 1;
}

int RunKeygenCommand(int argc, char** argv) {
  std::fprintf(stderr, "vabs keygen: not built yet\n");
  return 1;
}

}  // namespace vabs::coordinator
