// Placeholder implementations until the owning issue lands.
#include "bench/commands.h"

#include <cstdio>
#include <string>

#include "bench/bench_dispatch.h"
#include "bench/bench_learning.h"
#include "bench/bench_perception.h"
#include "bench/bench_render.h"
#include "bench/bench_sim.h"

namespace vabs::bench {

int RunBenchCommand(int argc, char** argv) {
  if (argc >= 2 && std::string(argv[1]) == "dispatch") return RunBenchDispatch(argc - 1, argv + 1);
  if (argc >= 2 && std::string(argv[1]) == "sim") return RunBenchSim(argc - 1, argv + 1);
  if (argc >= 2 && std::string(argv[1]) == "render") return RunBenchRender(argc - 1, argv + 1);
  if (argc >= 2 && std::string(argv[1]) == "train") return RunBenchTrain(argc - 1, argv + 1);
  if (argc >= 2 && std::string(argv[1]) == "eval") return RunBenchEval(argc - 1, argv + 1);
  if (argc >= 2 && std::string(argv[1]) == "perception") {
    return RunBenchPerception(argc - 1, argv + 1);
  }
  std::fprintf(stderr, "vabs bench: not built yet\n");
  return 1;
}

}  // namespace vabs::bench
