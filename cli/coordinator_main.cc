// vabs-coordinator: `vabs coordinator` in an executable of its own that links neither libtorch,
// OpenCV nor the simulator. The coordinator needs none of them, and loading them costs a
// process some 160 MB of resident memory and a few tenths of a second of CPU at start (their
// relocations and libtorch's operator registry). Cluster deployments and the dispatch benchmark
// run this one; `vabs coordinator` stays for a machine with only the vabs binary.
#include <cstdio>
#include <cstring>

#include "coordinator/commands.h"
#include "shared/version.h"

int main(int argc, char** argv) {
  if (argc > 1 && std::strcmp(argv[1], "--version") == 0) {
    std::printf("vabs-coordinator %s (%s)\n", vabs::ProductVersion(), vabs::CodeVersion());
    return 0;
  }
  // The command's parser reads argv[0] as its own name, as under `vabs coordinator`.
  return vabs::coordinator::RunCoordinatorCommand(argc, argv);
}
