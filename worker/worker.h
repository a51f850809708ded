// The worker process (docs/design.md): a DEALER socket on its I/O thread (this thread), one
// compute thread that runs jobs, heartbeats every interval while a job runs, reconnect with
// backoff, and RELEASE on SIGTERM.
#pragma once

#include <atomic>
#include <chrono>
#include <string>

#include "shared/status.h"

namespace vabs::worker {

struct WorkerOptions {
  std::string connect;     // coordinator endpoint, "tcp://127.0.0.1:5555"
  std::string worker_id;   // empty: <hostname>-<pid>
  std::string store_root;  // overrides the coordinator's store root when set
  // CURVE (both or neither): this worker's secret key file and the coordinator's public key
  // file. Empty: plain TCP.
  std::string curve_secret_path;
  std::string server_key_path;
  int threads = 1;         // compute threads a job may use
  std::string device = "cpu";  // torch device of the training and evaluation jobs ("cuda:0")
  std::chrono::milliseconds heartbeat_interval{1000};
  int liveness = 3;  // silent heartbeats before reconnecting
  std::chrono::milliseconds reconnect_min{1000};
  std::chrono::milliseconds reconnect_max{32000};
  // Without a word from the coordinator for this long, give up: Unavailable naming the
  // endpoint. 0: never.
  std::chrono::milliseconds give_up_after{0};
  // Set by a SIGTERM handler: hand the job back (RELEASE) and return OK.
  const std::atomic<bool>* terminate = nullptr;
};

// Serves jobs until the coordinator says Shutdown (OK) or `terminate` is set (OK, after a
// RELEASE of the running job). A finished job's RESULT is kept and re-sent (after a reconnect,
// or when unanswered for a liveness window) until the coordinator acknowledges it. Unavailable
// after give_up_after without a coordinator; FailedPrecondition if the coordinator rejects this
// worker (protocol version, too many malformed frames); InvalidArgument / NotFound / Corruption
// for bad CURVE flags or key files, before connecting. A failing job never ends the loop; a
// crash job ends the process.
Status RunWorker(const WorkerOptions& options);

}  // namespace vabs::worker
