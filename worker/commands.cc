// `vabs worker`: flags -> WorkerOptions -> RunWorker.
#include "worker/commands.h"

#include <sys/prctl.h>
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <csignal>
#include <cstdio>

#include "jobs/job.h"
#include "shared/log.h"
#include "worker/worker.h"
#include "shared/command_line.h"

namespace vabs::worker {
namespace {

// The one piece of process state a signal handler may touch.
std::atomic<bool> g_terminate{false};

void OnSignal(int) { g_terminate = true; }

}  // namespace

int RunWorkerCommand(int argc, char** argv) {
  CLI::App app{"Connect to a coordinator and run jobs until it says the study is over.",
               "vabs worker"};
  app.option_defaults()->always_capture_default();
  WorkerOptions options;
  int heartbeat_ms = 1000, reconnect_max_ms = 32000;
  double give_up_after_s = 900;
  bool verbose = false;
  app.add_option("--connect", options.connect, "coordinator endpoint, e.g. tcp://127.0.0.1:5555")
      ->required();
  app.add_option("--id", options.worker_id, "worker id (default <hostname>-<pid>)");
  app.add_option("--store", options.store_root,
                 "artifact store root (default: the one the coordinator names)");
  app.add_option("--threads", options.threads,
                 "threads this worker offers, reported to the coordinator; a job runs with the "
                 "threads its study fixes (compute_threads), so results never depend on it")
      ->check(CLI::Range(1, 256));
  app.add_option("--device", options.device,
                 "torch device of training and evaluation: cpu, cuda or cuda:N (a CUDA build "
                 "of libtorch: deploy/build.sh -DTorch_DIR=...)");
  app.add_option("--heartbeat-ms", heartbeat_ms, "heartbeat interval")
      ->check(CLI::Range(10, 60000));
  app.add_option("--liveness", options.liveness, "missed heartbeats before reconnecting")
      ->check(CLI::Range(1, 100));
  app.add_option("--reconnect-max-ms", reconnect_max_ms, "longest reconnect backoff")
      ->check(CLI::Range(10, 600000));
  app.add_option("--give-up-after", give_up_after_s,
                 "seconds without a coordinator before exiting non-zero (0: never)")
      ->check(CLI::Range(0.0, 30.0 * 86400));
  app.add_option("--curve-secret", options.curve_secret_path,
                 "CURVE: this worker's secret key file (from `vabs keygen`)");
  app.add_option("--server-key", options.server_key_path,
                 "CURVE: the coordinator's public key file (.pub)");
  pid_t parent_pid = 0;
  app.add_option("--parent-pid", parent_pid,
                 "stop (as on SIGTERM) when this process, the worker's parent, dies: vabs "
                 "local's workers");
  app.add_flag("-v,--verbose", verbose, "debug logging");
  if (int rc = ParseCommandLine(app, argc, argv); rc >= 0) return rc;
  if (Status s = jobs::CheckComputeDevice(options.device); !s.ok()) {
    std::fprintf(stderr, "vabs worker: %s\n", s.message().c_str());
    return 2;
  }
  SetLogTag("worker");
  if (verbose) SetLogLevel(LogLevel::kDebug);
  options.heartbeat_interval = std::chrono::milliseconds(heartbeat_ms);
  options.reconnect_min = std::min(std::chrono::milliseconds(1000), options.heartbeat_interval);
  options.reconnect_max = std::chrono::milliseconds(reconnect_max_ms);
  options.give_up_after = std::chrono::milliseconds(static_cast<int64_t>(give_up_after_s * 1000));
  options.terminate = &g_terminate;
  struct sigaction sa = {};
  sa.sa_handler = OnSignal;
  sigaction(SIGTERM, &sa, nullptr);
  sigaction(SIGINT, &sa, nullptr);
  if (parent_pid > 0) {
    // The kernel sends SIGTERM when the parent dies; a parent gone before this line is seen by
    // getppid (the worker was reparented).
    ::prctl(PR_SET_PDEATHSIG, SIGTERM);
    if (::getppid() != parent_pid) {
      std::fprintf(stderr, "vabs worker: parent %d is gone; not starting\n", int(parent_pid));
      return 1;
    }
  }
  const Status s = RunWorker(options);
  if (!s.ok()) {
    VABS_LOG(Error) << s.ToString();
    return 1;
  }
  return 0;
}

}  // namespace vabs::worker
