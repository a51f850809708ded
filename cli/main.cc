// The vabs binary: git-style subcommands, each implemented by the folder that owns it.
#include <cstdio>
#include <cstring>
#include <exception>
#include <string>

#include "bench/commands.h"
#include "coordinator/commands.h"
#include "jobs/commands.h"
#include "jobs/dataset_commands.h"
#include "jobs/perception_commands.h"
#include "results/commands.h"
#include "shared/blas_kernels.h"
#include "shared/subcommands.h"
#include "shared/version.h"
#include "sim/commands.h"
#include "worker/commands.h"

namespace {

using vabs::Subcommand;

constexpr Subcommand kSubcommands[] = {
    {"local", vabs::coordinator::RunLocalCommand,
     "run a study on this machine: a coordinator and N workers on loopback"},
    {"coordinator", vabs::coordinator::RunCoordinatorCommand,
     "serve a study's jobs to workers over ZeroMQ"},
    {"worker", vabs::worker::RunWorkerCommand, "connect to a coordinator and run jobs"},
    {"status", vabs::coordinator::RunStatusCommand, "print where a study stands (DB)"},
    {"retry", vabs::coordinator::RunRetryCommand,
     "run failed jobs of a study file again (DB [--stage S | --job KEY])"},
    {"plan", vabs::coordinator::RunPlanCommand, "jobs per kind and CPU hours of a study"},
    {"report", vabs::results::RunReportCommand, "print the study's tables (md, latex, csv, html)"},
    {"dashboard", vabs::results::RunDashboardCommand, "serve the dashboard of a study file"},
    {"cost", vabs::results::RunCostCommand, "Table I: annotation cost of a study's variants"},
    {"models", vabs::results::RunModelsCommand,
     "the trained models of a study file: variant, seed, path in the store"},
    {"export", vabs::results::RunExportCommand,
     "tidy rows of a study file (one episode or one model and condition each), CSV or JSON"},
    {"sim", vabs::sim::RunSimCommand,
     "simulator tools: episode, nocrash, map, routes, render, video"},
    {"drive", vabs::jobs::RunDriveCommand, "watch a trained policy drive a NoCrash episode (AVI)"},
    {"perception", vabs::jobs::RunPerceptionCommand,
     "perception models: show (RGB | ground truth | abstraction of held-out frames)"},
    {"dataset", vabs::jobs::RunDatasetCommand,
     "datasets: stats (samples, speeds, stops, starts, commands of a collected dataset)"},
    {"keygen", vabs::coordinator::RunKeygenCommand, "write a CURVE key pair"},
    {"bench", vabs::bench::RunBenchCommand, "benchmarks (JSON lines): dispatch, sim, render, train, eval, perception, collect"},
};

void PrintUsage(FILE* out) {
  std::fprintf(out,
               "usage: vabs <command> [options]   (vabs <command> --help, vabs --version)\n\n"
               "commands:\n");
  for (const auto& c : kSubcommands) std::fprintf(out, "  %-12s %s\n", c.name, c.help);
  std::fprintf(out,
               "\nexit status: 0 done, 1 the work failed, 2 a usage error or a bad input, 3 a "
               "study stopped by a signal (the same command resumes it)\n");
}

}  // namespace

int main(int argc, char** argv) {
  vabs::PinBlasKernels(argv);
  const bool version =
      argc >= 2 && (std::strcmp(argv[1], "--version") == 0 || std::strcmp(argv[1], "version") == 0);
  if (version) {
    std::printf("vabs %s (%s)\n", vabs::ProductVersion(), vabs::CodeVersion());
    // Training results depend on it (shared/blas_kernels.h).
    const char* blas = vabs::BlasCoreName();
    std::printf("blas kernels: %s\n", *blas != '\0' ? blas : "unknown");
    return 0;
  }
  const vabs::SubcommandChoice choice = vabs::ChooseSubcommand(kSubcommands, argc, argv);
  if (choice.missing) {
    PrintUsage(stderr);
    return 2;
  }
  if (choice.help) {
    PrintUsage(stdout);
    return 0;
  }
  if (choice.command == nullptr) {
    std::fprintf(stderr, "vabs: unknown command \"%s\"\n\n", choice.unknown.c_str());
    PrintUsage(stderr);
    return 2;
  }
  // Commands return their errors as exit codes; an exception that still escapes (a library the
  // command did not guard) is reported with the command line, not as an abort.
  const std::string name = choice.command->name;
  try {
    return vabs::RunSubcommand(*choice.command, "vabs", argc, argv);
  } catch (const std::exception& e) {
    std::string args;
    for (int i = 2; i < argc; ++i) args += std::string(" ") + argv[i];
    std::fprintf(stderr, "vabs %s: unexpected error: %s (running: vabs %s%s)\n", name.c_str(),
                 e.what(), name.c_str(), args.c_str());
    return 1;
  }
}
