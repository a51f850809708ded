// `vabs bench NAME ...`: dispatch to one benchmark; without a name (or with -h) the list.
#include "bench/commands.h"

#include <cstdio>
#include <string>

#include "bench/bench_collect.h"
#include "bench/bench_dispatch.h"
#include "bench/bench_learning.h"
#include "bench/bench_perception.h"
#include "bench/bench_render.h"
#include "bench/bench_sim.h"

namespace vabs::bench {
namespace {

struct Bench {
  const char* name;
  int (*run)(int argc, char** argv);
  const char* help;
};

constexpr Bench kBenches[] = {
    {"dispatch", RunBenchDispatch, "noop jobs through the real coordinator vs GNU parallel"},
    {"sim", RunBenchSim, "simulator world steps/s per density (no camera, one thread)"},
    {"render", RunBenchRender, "front-camera frames/s (RGB + labels + depth + boxes)"},
    {"train", RunBenchTrain, "CILRS training samples/s: our trainer vs the same model in PyTorch"},
    {"eval", RunBenchEval, "closed-loop evaluation episodes/s: batched vs one at a time"},
    {"perception", RunBenchPerception, "perception train / inference images/s and GFLOP/s"},
    {"collect", RunBenchCollect, "the collect job's peak RSS and frames/s at several sizes"},
};

void PrintUsage(FILE* out) {
  std::fprintf(out,
               "usage: vabs bench <name> [options]   (vabs bench <name> --help)\n"
               "benchmarks print JSON lines; names:\n");
  for (const auto& b : kBenches) std::fprintf(out, "  %-10s %s\n", b.name, b.help);
}

}  // namespace

int RunBenchCommand(int argc, char** argv) {
  if (argc < 2) {
    PrintUsage(stderr);
    return 2;
  }
  const std::string name = argv[1];
  if (name == "--help" || name == "-h" || name == "help") {
    PrintUsage(stdout);
    return 0;
  }
  for (const auto& b : kBenches) {
    if (name == b.name) {
      std::string full = "vabs bench " + name;  // the benchmark's usage line names it so
      argv[1] = full.data();
      return b.run(argc - 1, argv + 1);
    }
  }
  std::fprintf(stderr, "vabs bench: unknown benchmark \"%s\"\n\n", name.c_str());
  PrintUsage(stderr);
  return 2;
}

}  // namespace vabs::bench
