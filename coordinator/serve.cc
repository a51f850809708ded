// Study setup, local worker processes (spawned from /proc/self/exe: this library does not
// link the worker), progress bar and summary.
#include "coordinator/serve.h"

#include <google/protobuf/text_format.h>
#include <signal.h>
#include <sys/ioctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <ctime>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <thread>
#include <vector>

#include "coordinator/coordinator.h"
#include "coordinator/study_plan.h"
#include "coordinator/study_status.h"
#include "results/study_status.h"
#include "results/dashboard.h"
#include "shared/log.h"
#include "shared/subprocess.h"
#include "shared/textproto.h"

namespace vabs::coordinator {
namespace {

// Worker processes of local mode, respawned when one dies (a crash job takes its worker down).
class WorkerPool {
 public:
  WorkerPool(std::string endpoint, const ServeOptions& options)
      : endpoint_(std::move(endpoint)),
        options_(options),
        log_path_(options.db_path + ".workers.log") {}
  ~WorkerPool() { Stop(); }

  Status Start(int n) {
    for (int i = 0; i < n; ++i) VABS_RETURN_IF_ERROR(Spawn(i));
    return Status::Ok();
  }

  // Reaps dead workers and starts replacements while the study runs.
  void Supervise() {
    for (size_t i = 0; i < pids_.size(); ++i) {
      if (pids_[i] <= 0) continue;
      const std::optional<int> status = TryWaitStatus(pids_[i]);
      if (!status) continue;
      pids_[i] = -1;
      if (terminated_ || (WIFEXITED(*status) && WEXITSTATUS(*status) == 0)) continue;
      if (++restarts_ > kMaxRestarts) {
        VABS_LOG(Error) << "workers died " << restarts_ << " times; not restarting (see "
                        << log_path_ << ")";
        continue;
      }
      VABS_LOG(Warning) << "worker " << i << " died ("
                        << (WIFSIGNALED(*status) ? "signal " + std::to_string(WTERMSIG(*status))
                                                 : "exit " + std::to_string(WEXITSTATUS(*status)))
                        << "); starting another (log: " << log_path_ << ")";
      (void)Spawn(static_cast<int>(i));
    }
  }

  // Stopping (Ctrl-C, SIGTERM): each worker hands its job back (RELEASE) and exits.
  void Terminate() {
    if (terminated_) return;
    terminated_ = true;
    for (pid_t pid : pids_) {
      if (pid > 0) ::kill(pid, SIGTERM);
    }
  }

  // The coordinator told the connected ones to shut down. A worker gets a bounded grace to
  // exit, then SIGTERM (which a worker answers by leaving cleanly), then SIGKILL; each step is
  // logged, so a stuck worker never hangs `vabs local`.
  void Stop() {
    WaitWithGrace(pids_, kExitGrace, kTermGrace,
                  [](size_t i, pid_t pid, int sig, std::chrono::milliseconds waited) {
                    VABS_LOG(Warning) << "worker " << i << " (pid " << pid << ") still running "
                                      << waited.count() << " ms "
                                      << (sig == SIGTERM ? "after the study ended"
                                                         : "after SIGTERM")
                                      << "; sending " << (sig == SIGKILL ? "SIGKILL" : "SIGTERM");
                  });
  }

 private:
  static constexpr int kMaxRestarts = 100;
  static constexpr std::chrono::milliseconds kExitGrace{5000};
  static constexpr std::chrono::milliseconds kTermGrace{5000};

  Status Spawn(int slot) {
    SpawnSpec spec;
    spec.exe = kSelfExe;
    spec.argv = {
        "vabs",           "worker",
        "--connect",      endpoint_,
        // Unique per process: a second `vabs local` on the file never reuses an id.
        "--id",           "local-" + std::to_string(slot) + "-" + std::to_string(restarts_) +
                              "-" + std::to_string(::getpid()),
        "--heartbeat-ms", std::to_string(options_.heartbeat_ms),
        "--liveness",     std::to_string(options_.liveness),
        // The worker stops (hands its job back) when this process dies, even by kill -9.
        "--parent-pid",   std::to_string(::getpid())};
    spec.stdout_path = log_path_;
    spec.stderr_path = log_path_;
    auto pid = vabs::Spawn(spec);
    if (!pid.ok()) return Status::Unavailable("cannot start a worker process from /proc/self/exe");
    if (static_cast<size_t>(slot) >= pids_.size()) pids_.resize(slot + 1, -1);
    pids_[slot] = *pid;
    return Status::Ok();
  }

  std::string endpoint_;
  const ServeOptions& options_;
  std::string log_path_;
  std::vector<pid_t> pids_;
  int restarts_ = 0;
  bool terminated_ = false;
};

// A running job as `vabs status --json` and the dashboard list it (results/progress.h).
nlohmann::json RunningJobJson(const RunningJob& r) {
  auto known = [&r](auto v) {
    return r.has_progress ? nlohmann::json(v) : nlohmann::json(nullptr);
  };
  return {{"key", r.key},
          {"stage", r.stage},
          {"variant", r.variant},
          {"training_seed",
           r.training_seed < 0 ? nlohmann::json(nullptr) : nlohmann::json(r.training_seed)},
          {"worker", r.worker},
          {"attempt", r.attempt},
          {"step", known(r.step)},
          {"total_steps", known(r.total_steps)},
          {"loss", known(r.loss)},
          {"samples_per_s", known(r.samples_per_s)},
          {"eta_s", known(r.eta_s)},
          {"age_s", known(r.age_s)}};
}

// The running job that holds the study up: the longest ETA, else the least done; null if no
// running job has reported progress.
const RunningJob* Slowest(const std::vector<RunningJob>& running) {
  auto left = [](const RunningJob& r) {
    const double done = r.total_steps > 0 ? double(r.step) / double(r.total_steps) : 0.0;
    return std::make_pair(r.eta_s, 1.0 - done);
  };
  const RunningJob* slowest = nullptr;
  for (const auto& r : running) {
    if (r.has_progress && (slowest == nullptr || left(r) > left(*slowest))) slowest = &r;
  }
  return slowest;
}

// One line on stderr: the study's counts, then its slowest running job. On a terminal, a bar
// redrawn in place and cut to its width; into a file, a timestamped line every 20 s, whole.
class ProgressBar {
 public:
  ProgressBar() : tty_(::isatty(2)) {}
  static std::string UtcNow() {
    const std::time_t t = std::chrono::system_clock::to_time_t(std::chrono::system_clock::now());
    std::tm tm{};
    gmtime_r(&t, &tm);
    char buf[32];
    std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", &tm);
    return buf;
  }
  void Show(const Snapshot& s) {
    const auto now = std::chrono::steady_clock::now();
    if (!tty_ && !s.finished && printed_ && now - last_ < std::chrono::seconds(20)) return;
    printed_ = true;
    last_ = now;
    const int64_t total = std::max<int64_t>(1, s.jobs.total());
    const int width = 30;
    const int filled = static_cast<int>(width * (s.jobs.done + s.jobs.failed) / total);
    std::string bar(filled, '#');
    bar.resize(width, '.');
    // Long jobs finish a few an hour: three decimals below one job a second.
    char rate[32];
    std::snprintf(rate, sizeof rate, s.jobs_per_s < 1 ? "%.3f" : "%.1f", s.jobs_per_s);
    char head[256];
    std::snprintf(head, sizeof(head),
                  "[%s] %lld done / %lld running / %lld queued / %lld failed / %lld total  "
                  "%s jobs/s  ETA %s",
                  bar.c_str(), static_cast<long long>(s.jobs.done),
                  static_cast<long long>(std::max<int64_t>(0, s.jobs.running - s.queued)),
                  static_cast<long long>(s.queued), static_cast<long long>(s.jobs.failed),
                  static_cast<long long>(s.jobs.total()), rate,
                  FormatSeconds(s.eta_s).c_str());
    // A log has no use for the bar; it wants the time of each line.
    std::string line = tty_ ? std::string(head) : UtcNow() + " " + (head + width + 3);
    if (const RunningJob* slowest = Slowest(s.running); slowest != nullptr && !s.finished) {
      line += "  | " + FormatRunningJob(RunningJobJson(*slowest));
      if (s.running.size() > 1) line += " (+" + std::to_string(s.running.size() - 1) + ")";
    }
    const size_t columns = Columns();
    if (tty_ && line.size() > columns) line.resize(columns);
    // On a terminal: back to the start, the line, then erase what a longer line left.
    std::fprintf(stderr, "%s%s%s", tty_ ? "\r" : "", line.c_str(), tty_ ? "\x1b[K" : "\n");
    if (tty_ && s.finished) std::fprintf(stderr, "\n");
    std::fflush(stderr);
  }

 private:
  // The terminal's width less one (a full line would wrap on some terminals); 160 otherwise.
  size_t Columns() const {
    struct winsize ws {};
    if (tty_ && ::ioctl(2, TIOCGWINSZ, &ws) == 0 && ws.ws_col > 20) return ws.ws_col - 1;
    return 160;
  }

  bool tty_;
  bool printed_ = false;
  std::chrono::steady_clock::time_point last_{};
};

Result<StudyInput> BuildStudy(const ServeOptions& options) {
  StudyInput study;
  if (options.noop_jobs > 0) {
    study.name = "noop_" + std::to_string(options.noop_jobs);
    study.seed = 1;
    study.spec_text = "noop jobs: " + std::to_string(options.noop_jobs);
    study.jobs = NoopPlan(options.noop_jobs, study.seed);
    return study;
  }
  VABS_ASSIGN_OR_RETURN(proto::StudySpec spec, LoadStudySpec(options.spec_path));
  std::vector<proto::JobSpec> jobs = PlanStudy(spec);
  VABS_RETURN_IF_ERROR(CheckRunnable(jobs, options.spec_path));
  study.name = spec.name();
  study.seed = spec.seed();
  google::protobuf::TextFormat::PrintToString(spec, &study.spec_text);
  study.jobs = std::move(jobs);
  study.max_attempts = spec.retry().max_attempts() > 0 ? spec.retry().max_attempts() : 3;
  study.spec = spec;
  study.max_job_s = spec.retry().max_job_s();
  return study;
}

nlohmann::json SnapshotJson(const Snapshot& s) {
  nlohmann::json running = nlohmann::json::array();
  for (const auto& r : s.running) running.push_back(RunningJobJson(r));
  nlohmann::json stages = nlohmann::json::object();
  for (const auto& [name, c] : s.by_stage) {
    stages[name] = {
        {"pending", c.pending}, {"running", c.running}, {"done", c.done}, {"failed", c.failed}};
  }
  return {{"study", s.study},
          {"jobs",
           {{"pending", s.jobs.pending},
            {"running", s.jobs.running},
            {"done", s.jobs.done},
            {"failed", s.jobs.failed},
            {"total", s.jobs.total()}}},
          {"stages", stages},
          {"imported", s.imported},
          {"workers_alive", s.workers_alive},
          {"protocol_errors", s.protocol_errors},
          {"peers_banned", s.peers_banned},
          {"curve", s.curve ? nlohmann::json{{"accepted", s.curve_accepted},
                                             {"refused", s.curve_refused},
                                             {"handshake_failures", s.handshake_failures}}
                            : nlohmann::json(nullptr)},
          {"jobs_per_s", s.jobs_per_s},
          {"eta_s", s.eta_s},
          {"elapsed_s", s.elapsed_s},
          {"finished", s.finished},
          {"queued", s.queued},
          {"running", running}};
}

// The coordinator's options from the command's; on_tick is the caller's.
CoordinatorOptions CoordinatorOptionsOf(const ServeOptions& options) {
  CoordinatorOptions copts;
  copts.db_path = options.db_path;
  copts.store_root = options.store_root;
  copts.bind = options.bind;
  copts.curve_secret_path = options.curve_secret;
  copts.allow_list_path = options.allow_list;
  copts.heartbeat_interval = std::chrono::milliseconds(options.heartbeat_ms);
  copts.liveness = options.liveness;
  copts.prefetch = options.prefetch;
  copts.commit_window = std::chrono::microseconds(options.commit_window_us);
  copts.stop = options.stop;
  copts.reload = options.reload;
  copts.linger = std::chrono::milliseconds(options.linger_ms);
  copts.resume_grace = std::chrono::milliseconds(options.resume_grace_ms);
  // Local mode stops its own workers: wait for their RELEASE, so a stop is no failure.
  if (options.workers > 0) copts.stop_drain = std::chrono::milliseconds(5000);
  return copts;
}

// --http HOST:PORT: the dashboard of the study file with the coordinator's live snapshot,
// started (its URL on stderr).
Result<std::unique_ptr<results::DashboardServer>> StartDashboard(const ServeOptions& options,
                                                                  const Coordinator& c) {
  results::DashboardOptions d;
  const auto colon = options.http.rfind(':');
  d.host = colon == std::string::npos ? options.http : options.http.substr(0, colon);
  d.port = colon == std::string::npos ? 0 : std::atoi(options.http.c_str() + colon + 1);
  d.live_status = [&c] { return SnapshotJson(c.snapshot()).dump(); };
  auto dashboard = std::make_unique<results::DashboardServer>(options.db_path, d);
  VABS_RETURN_IF_ERROR(dashboard->Start().status());
  std::fprintf(stderr, "dashboard: %s\n", dashboard->url().c_str());
  return dashboard;
}

// The summary of a finished run on stdout: with --json one object (the schedule read back
// from the file like `vabs status`), else the study's status and a line of figures. The
// coordinator must have released the file.
void PrintRunSummary(const ServeOptions& options, const Snapshot& s, nlohmann::json summary,
                     int64_t ran, double run_s) {
  if (options.json) {
    // The makespan against its lower bound.
    summary["schedule"] = nullptr;
    if (auto status = results::ReadStudyStatus(options.db_path); status.ok()) {
      for (const auto& study : (*status)["studies"]) {
        if (study["name"] == s.study) summary["schedule"] = study["schedule"];
      }
    }
    std::printf("%s\n", summary.dump().c_str());
  } else {
    auto status = results::ReadStudyStatus(options.db_path);
    if (status.ok()) std::printf("%s", FormatStudyStatus(*status).c_str());
    std::printf(
        "%lld jobs run in %.2f s (%.0f jobs/s), %lld imported from the artifact store; "
        "coordinator peak RSS %.1f MB\n",
        static_cast<long long>(ran), run_s, ran / std::max(run_s, 1e-9),
        static_cast<long long>(s.imported), summary["peak_rss_mb"].get<double>());
  }
  std::fflush(stdout);
}

}  // namespace

Status CheckStudy(const ServeOptions& options) { return BuildStudy(options).status(); }

int ServeStudy(const ServeOptions& options) {
  // Everything about the spec is checked before the study file is touched.
  auto study = BuildStudy(options);
  if (!study.ok()) {
    std::fprintf(stderr, "%s\n", study.status().message().c_str());
    return 2;
  }
  const int64_t planned = static_cast<int64_t>(study->jobs.size());
  const auto setup_start = std::chrono::steady_clock::now();
  CoordinatorOptions copts = CoordinatorOptionsOf(options);
  ProgressBar bar;
  std::unique_ptr<WorkerPool> pool;
  copts.on_tick = [&](const Snapshot& s) {
    if (pool && s.stopping) pool->Terminate();
    if (pool) pool->Supervise();
    if (options.progress) bar.Show(s);
  };
  auto coordinator = Coordinator::Create(std::move(copts), std::move(study).value());
  if (!coordinator.ok()) {
    std::fprintf(stderr, "vabs: %s\n", coordinator.status().ToString().c_str());
    // A file that belongs to another study or another coordinator is refused before any
    // job runs: a usage error, like a bad spec.
    return coordinator.status().code() == StatusCode::kFailedPrecondition ? 2 : 1;
  }
  const Coordinator& c = **coordinator;
  const double setup_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - setup_start).count();
  const int64_t done_before = c.snapshot().jobs.done;
  VABS_LOG(Info) << "serving on " << c.endpoint() << " (" << planned << " jobs, " << done_before
                 << " already done)";
  if (!options.endpoint_file.empty()) {
    Status s = WriteFileAtomic(options.endpoint_file, c.endpoint() + "\n");
    if (!s.ok()) {
      std::fprintf(stderr, "vabs: %s\n", s.ToString().c_str());
      return 1;
    }
  }
  std::unique_ptr<results::DashboardServer> dashboard;
  if (!options.http.empty()) {
    auto started = StartDashboard(options, c);
    if (!started.ok()) {
      std::fprintf(stderr, "vabs: %s\n", started.status().ToString().c_str());
      return 1;
    }
    dashboard = std::move(started).value();
  }
  const Snapshot at_start = c.snapshot();
  if (options.workers > 0 && at_start.jobs.pending + at_start.jobs.running > 0) {
    pool = std::make_unique<WorkerPool>(c.endpoint(), options);
    Status s = pool->Start(options.workers);
    if (!s.ok()) {
      std::fprintf(stderr, "vabs: %s\n", s.ToString().c_str());
      return 1;
    }
  }
  const auto run_start = std::chrono::steady_clock::now();
  const Status run = (*coordinator)->Run();
  const double run_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - run_start).count();
  if (pool) pool->Stop();
  const Snapshot s = c.snapshot();
  if (!run.ok()) {
    std::fprintf(stderr, "vabs: %s\n", run.ToString().c_str());
    // Stopped by a signal: nothing failed, the same command resumes the study.
    return run.code() == StatusCode::kCancelled ? kExitStopped : kExitFailed;
  }
  const int64_t ran = s.jobs.done - done_before;
  nlohmann::json summary = SnapshotJson(s);
  summary["db"] = options.db_path;
  summary["setup_s"] = setup_s;
  summary["run_s"] = run_s;
  summary["jobs_run"] = ran;
  summary["run_jobs_per_s"] = run_s > 0 ? ran / run_s : 0.0;
  summary["peak_rss_mb"] = Coordinator::PeakRssMb();
  dashboard.reset();  // it reads the coordinator's snapshot
  coordinator.value().reset();  // releases the file before reading it back
  PrintRunSummary(options, s, std::move(summary), ran, run_s);
  if (s.jobs.failed > 0) {
    std::fprintf(stderr,
                 "vabs: %lld jobs failed (vabs status %s names them and why); once the cause is "
                 "fixed, vabs retry %s puts them back, and the same command runs them\n",
                 static_cast<long long>(s.jobs.failed), options.db_path.c_str(),
                 options.db_path.c_str());
    return kExitFailed;
  }
  return 0;
}

}  // namespace vabs::coordinator
