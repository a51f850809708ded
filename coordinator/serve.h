// Running a study from the command line: `vabs coordinator` serves it to workers that
// connect on their own; `vabs local` also starts N worker processes on loopback and shows a
// progress bar. Both end with a summary (a table, or one JSON line with --json).
#pragma once

#include <atomic>
#include <cstdint>
#include <string>

#include "shared/status.h"

namespace vabs::coordinator {

struct ServeOptions {
  std::string spec_path;  // the study spec (.textproto)
  int64_t noop_jobs = 0;  // instead of a spec: N independent noop jobs (benchmarks)
  std::string db_path;
  std::string store_root;
  std::string bind = "tcp://127.0.0.1:*";
  std::string curve_secret;  // CURVE: coordinator secret key file (with allow_list)
  std::string allow_list;    // CURVE: allowed worker public keys
  std::string endpoint_file;  // if set, the bound endpoint is written there
  std::string http;           // dashboard address "127.0.0.1:8080" (if built in)
  int heartbeat_ms = 1000;
  int liveness = 3;
  int prefetch = 1;          // jobs queued on a worker beyond its threads
  int commit_window_us = 0;  // group commit: longest a change waits for its commit
  int linger_ms = 0;         // after the study, answer late workers "study over" this long
  int resume_grace_ms = 0;   // restored leases wait this long for their worker (0: auto)
  int workers = 0;           // > 0: spawn this many `vabs worker` processes (local mode)
  bool progress = false;     // progress bar on stderr
  bool json = false;         // summary as one JSON line on stdout
  const std::atomic<bool>* stop = nullptr;
  std::atomic<bool>* reload = nullptr;  // SIGHUP: re-read the allow-list
};

// Exit codes of `vabs local` and `vabs coordinator` (docs/operations.md).
inline constexpr int kExitFailed = 1;   // some jobs failed, or the coordinator could not run
inline constexpr int kExitUsage = 2;    // a bad spec or flag: nothing was written
inline constexpr int kExitStopped = 3;  // stopped by SIGINT / SIGTERM: the same command resumes

// Returns the process exit code: 0 when every job is done, else one of the above (with a
// message on stderr).
int ServeStudy(const ServeOptions& options);
// The checks ServeStudy makes of the spec before it touches anything (parse, plan, runnable
// kinds): commands call it before they create the folders of --db and --store, so that a bad
// spec leaves nothing behind.
Status CheckStudy(const ServeOptions& options);

}  // namespace vabs::coordinator
