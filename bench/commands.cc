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
#include "shared/subcommands.h"

namespace vabs::bench {
namespace {

constexpr Subcommand kBenches[] = {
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
  const SubcommandChoice choice = ChooseSubcommand(kBenches, argc, argv);
  if (choice.missing || choice.help) {
    PrintUsage(choice.help ? stdout : stderr);
    return choice.help ? 0 : 2;
  }
  if (choice.command == nullptr) {
    std::fprintf(stderr, "vabs bench: unknown benchmark \"%s\"\n\n", choice.unknown.c_str());
    PrintUsage(stderr);
    return 2;
  }
  return RunSubcommand(*choice.command, "vabs bench", argc, argv);
}

}  // namespace vabs::bench
