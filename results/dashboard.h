// The study dashboard: an HTTP server (cpp-httplib) over a study file that shows progress,
// the report's tables filling in, stacked success / collision / timeout bars and training-loss
// curves. Served by `vabs dashboard DB` for a finished file and by the coordinator (--http)
// while a study runs.
#pragma once

#include <functional>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>

#include "results/db.h"
#include "results/report.h"
#include "shared/status.h"

namespace vabs::results {

// True for a host only this machine can reach: 127.x.x.x, localhost, ::1.
bool IsLoopbackHost(const std::string& host);

struct DashboardOptions {
  std::string host = "127.0.0.1";  // loopback unless told otherwise (docs/design.md)
  int port = 0;                    // 0 = an ephemeral port; see DashboardServer::port()
  // Live progress as a JSON object text (jobs by state, workers alive, jobs/s, ETA, the
  // "running" jobs with their progress, as StudyStatusFromDb), called
  // from the server's threads: must be thread safe. Empty: progress is read from the file.
  std::function<std::string()> live_status;
  int poll_ms = 2000;  // how often the page refreshes
};

// Serves, from `db_path` (one read-only connection per request):
//   GET /             the page (self-contained: inline CSS and JS, no external resources)
//   GET /api/status   progress JSON (live_status, or StudyStatusFromDb)
//   GET /api/tables   the report as JSON: {study, tables: [{id, title, headers, rows,
//                     records}], bars, curves}
//   GET /api/fragment the report's tables and SVG charts as an HTML fragment
// Not copyable. Start/Stop from one thread.
class DashboardServer {
 public:
  DashboardServer(std::string db_path, DashboardOptions options);
  ~DashboardServer();  // stops the server
  DashboardServer(const DashboardServer&) = delete;
  DashboardServer& operator=(const DashboardServer&) = delete;

  // Binds and serves on a background thread. Returns the bound port; Unavailable if the
  // address cannot be bound (naming it).
  Result<int> Start();
  // Stops serving and joins the thread. Idempotent.
  void Stop();
  // Blocks until Stop() is called from another thread or a signal handler's watcher.
  void Wait();
  int port() const { return port_; }
  std::string url() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  std::string db_path_;
  DashboardOptions options_;
  int port_ = 0;
};

// Progress read from the study file: {"source": "db", "jobs": {state: n}, "total",
// "done", "failed", "workers_alive", "jobs_per_s", "eta_s", "finished", "running": [the
// running jobs with their latest committed progress, results/progress.h]}.
Result<nlohmann::json> StudyStatusFromDb(Db& db);

// The report as the JSON object /api/tables serves.
Result<nlohmann::json> ReportJson(Db& db);
nlohmann::json ReportJson(const Report& report);

}  // namespace vabs::results
