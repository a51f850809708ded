// `vabs local`, `vabs coordinator`, `vabs status`, `vabs keygen`: flags -> options -> library.
#include "coordinator/commands.h"

#include <CLI/CLI.hpp>
#include <csignal>
#include <cstdio>
#include <filesystem>
#include <nlohmann/json.hpp>

#include "coordinator/curve_auth.h"
#include "coordinator/serve.h"
#include "coordinator/study_estimate.h"
#include "coordinator/study_plan.h"
#include "coordinator/study_status.h"
#include "results/study_status.h"
#include "results/db.h"
#include "results/state_store.h"
#include "shared/log.h"
#include "shared/command_line.h"

namespace vabs::coordinator {
namespace {

// The one piece of process state a signal handler may touch.
std::atomic<bool> g_stop{false};
std::atomic<bool> g_reload{false};  // SIGHUP: re-read the allow-list

void OnSignal(int) { g_stop = true; }
void OnHangup(int) { g_reload = true; }

void InstallSignalHandlers() {
  struct sigaction sa = {};
  sa.sa_handler = OnSignal;
  sigaction(SIGTERM, &sa, nullptr);
  sigaction(SIGINT, &sa, nullptr);
  struct sigaction hup = {};
  hup.sa_handler = OnHangup;
  sigaction(SIGHUP, &hup, nullptr);
}

// The artifact store's default place: the folder "store" beside the study file.
std::string StoreBeside(const std::string& db_path) {
  return (std::filesystem::path(db_path).parent_path() / "store").string();
}

// Flags shared by `local` and `coordinator`.
void AddServeFlags(CLI::App& app, ServeOptions& o, bool& verbose, const std::string& store_help) {
  app.add_option("--db", o.db_path,
                 "study file (SQLite); resumed if it exists; its folder is created");
  app.add_option("--store", o.store_root, store_help);
  app.add_option("--heartbeat-ms", o.heartbeat_ms, "heartbeat interval")
      ->check(CLI::Range(10, 60000));
  app.add_option("--liveness", o.liveness, "missed heartbeats before a worker is lost")
      ->check(CLI::Range(1, 100));
  app.add_option("--resume-grace-ms", o.resume_grace_ms,
                 "after a restart, how long a running job waits for its worker to reconnect; "
                 "0 = auto: 32 s + twice the liveness window")
      ->check(CLI::Range(0, 3600000));
  app.add_option("--prefetch", o.prefetch, "jobs queued on a worker beyond the one it runs")
      ->check(CLI::Range(0, 64));
  app.add_option("--commit-window-us", o.commit_window_us,
                 "group commit: longest a state change waits for its transaction")
      ->check(CLI::Range(0, 1000000));
  app.add_option("--http", o.http, "serve the dashboard on ADDR (host:port), e.g. 127.0.0.1:8080");
  app.add_option("--endpoint-file", o.endpoint_file, "write the bound endpoint to this file");
  app.add_flag("--json", o.json, "print the summary as one JSON line");
  app.add_flag("-v,--verbose", verbose, "debug logging");
}

// True for addresses only this machine can reach: ipc://, inproc://, tcp://127.*, tcp://[::1],
// tcp://localhost.
bool IsLoopback(const std::string& bind) {
  if (bind.rfind("ipc://", 0) == 0 || bind.rfind("inproc://", 0) == 0) return true;
  if (bind.rfind("tcp://", 0) != 0) return false;
  const std::string host = bind.substr(6, bind.rfind(':') - 6);
  return host.rfind("127.", 0) == 0 || host == "localhost" || host == "[::1]";
}

// The folders of --db and --store, so that `--db out/study.db` works in a fresh folder.
int CreateFolders(const char* command, const ServeOptions& o) {
  // A bad spec stops before anything is made.
  if (Status s = CheckStudy(o); !s.ok()) {
    std::fprintf(stderr, "%s\n", s.message().c_str());
    return 2;
  }
  auto make = [&](const std::filesystem::path& dir, const char* flag) {
    if (dir.empty()) return true;
    std::error_code ec;
    std::filesystem::create_directories(dir, ec);
    if (ec) {
      std::fprintf(stderr, "vabs %s: cannot create the folder %s of %s: %s\n", command, dir.c_str(),
                   flag, ec.message().c_str());
      return false;
    }
    return true;
  };
  if (!make(std::filesystem::path(o.db_path).parent_path(), "--db")) return 2;
  if (!make(o.store_root, "--store")) return 2;
  // An existing --db must be a vabs study file: refused here, before the coordinator puts its
  // lock file beside another program's database. (Opening without migrations changes nothing.)
  std::error_code ec;
  if (std::filesystem::exists(o.db_path, ec) && std::filesystem::file_size(o.db_path, ec) > 0) {
    results::OpenOptions probe;
    probe.create = false;
    probe.migrate = false;
    auto db = results::Db::Open(o.db_path, probe);
    if (!db.ok() && db.status().code() == StatusCode::kFailedPrecondition) {
      std::fprintf(stderr, "vabs %s: --db %s\n", command, db.status().message().c_str());
      return 2;
    }
  }
  return -1;
}

}  // namespace

int RunLocalCommand(int argc, char** argv) {
  CLI::App app{"Run a study on this machine: a coordinator and N one-thread workers on loopback.",
               "vabs local"};
  app.option_defaults()->always_capture_default();
  ServeOptions o;
  bool verbose = false;
  o.workers = 2;
  o.db_path = "study.db";
  app.add_option("study", o.spec_path, "study spec (.textproto)")->required();
  app.add_option("--workers", o.workers, "worker processes")->check(CLI::Range(1, 256));
  AddServeFlags(app, o, verbose,
                "artifact store root (finished keys are reused); created if missing; default: "
                "the folder \"store\" beside --db");
  o.progress = true;
  app.add_flag("--progress,!--no-progress", o.progress,
               "progress on stderr (a bar on a terminal, timestamped lines into a file)");
  if (int rc = ParseCommandLine(app, argc, argv); rc >= 0) return rc;
  SetLogTag("local");
  SetLogLevel(verbose ? LogLevel::kDebug : LogLevel::kWarning);
  // The store beside the study file: `--db out/quick.db` keeps its artifacts in out/store.
  if (o.store_root.empty()) {
    o.store_root = StoreBeside(o.db_path);
  }
  if (int rc = CreateFolders("local", o); rc >= 0) return rc;
  o.stop = &g_stop;
  InstallSignalHandlers();
  return ServeStudy(o);
}

int RunCoordinatorCommand(int argc, char** argv) {
  CLI::App app{"Serve a study's jobs to workers over ZeroMQ until every job is done or failed.",
               "vabs coordinator"};
  app.option_defaults()->always_capture_default();
  ServeOptions o;
  bool verbose = false;
  // Loopback unless told otherwise: a network address needs CURVE or --insecure.
  o.bind = "tcp://127.0.0.1:5555";
  o.db_path = "study.db";
  app.add_option("study", o.spec_path, "study spec (.textproto)");
  app.add_option("--bind", o.bind,
                 "ZeroMQ address to bind (tcp://HOST:PORT, PORT may be *); a non-loopback "
                 "HOST needs --curve-secret/--allow-list or --insecure");
  app.add_option("--noop-jobs", o.noop_jobs, "instead of a study: N noop jobs (benchmarks)")
      ->check(CLI::Range(int64_t{0}, int64_t{100000000}));
  app.add_flag("--progress,!--no-progress", o.progress,
               "progress on stderr (a bar on a terminal, timestamped lines into a file)");
  app.add_option("--curve-secret", o.curve_secret,
                 "CURVE: this coordinator's secret key file (from `vabs keygen`)");
  app.add_option("--allow-list", o.allow_list,
                 "CURVE: file of worker public keys to admit, one per line");
  double linger_s = 3;
  app.add_option("--linger", linger_s,
                 "seconds to keep answering after the study ends, so late workers exit 0")
      ->check(CLI::Range(0.0, 3600.0));
  bool insecure = false;
  app.add_flag("--insecure", insecure,
               "allow a non-loopback --bind without CURVE (only on a network you trust)");
  AddServeFlags(app, o, verbose,
                "artifact store root, on a filesystem every worker reaches (finished keys are "
                "reused); created if missing; a study of real jobs needs it, unless every "
                "worker is given its own --store");
  if (int rc = ParseCommandLine(app, argc, argv); rc >= 0) return rc;
  if (o.spec_path.empty() == (o.noop_jobs == 0)) {
    std::fprintf(stderr, "vabs coordinator: give a study spec or --noop-jobs N (one of them)\n");
    return 2;
  }
  if (o.curve_secret.empty() != o.allow_list.empty()) {
    std::fprintf(stderr,
                 "vabs coordinator: --curve-secret and --allow-list go together: give both "
                 "(CURVE with an allow-list of worker keys) or neither\n");
    return 2;
  }
  if (o.curve_secret.empty() && !IsLoopback(o.bind) && !insecure) {
    std::fprintf(stderr,
                 "vabs coordinator: refusing to bind %s without CURVE: any host that reaches it "
                 "could take jobs or send results. Give --curve-secret FILE --allow-list FILE "
                 "(see `vabs keygen`), bind a loopback address, or pass --insecure on a network "
                 "you trust\n",
                 o.bind.c_str());
    return 2;
  }
  if (o.db_path.empty()) o.db_path = "study.db";
  o.linger_ms = static_cast<int>(linger_s * 1000);
  if (int rc = CreateFolders("coordinator", o); rc >= 0) return rc;
  SetLogTag("coordinator");
  if (verbose) SetLogLevel(LogLevel::kDebug);
  o.stop = &g_stop;
  o.reload = &g_reload;
  InstallSignalHandlers();
  return ServeStudy(o);
}

int RunStatusCommand(int argc, char** argv) {
  CLI::App app{"Print where the study of a study file stands.", "vabs status"};
  std::string db;
  bool json = false;
  app.add_option("db", db, "study file (SQLite)")->required();
  app.add_flag("--json", json, "one JSON object");
  if (int rc = ParseCommandLine(app, argc, argv); rc >= 0) return rc;
  auto status = results::ReadStudyStatus(db);
  if (!status.ok()) {
    std::fprintf(stderr, "vabs status: %s\n", status.status().ToString().c_str());
    const StatusCode code = status.status().code();
    return code == StatusCode::kNotFound || code == StatusCode::kFailedPrecondition ||
                   code == StatusCode::kInvalidArgument
               ? 2
               : 1;
  }
  if (json)
    std::printf("%s\n", status->dump().c_str());
  else
    std::printf("%s", FormatStudyStatus(*status).c_str());
  return 0;
}

int RunRetryCommand(int argc, char** argv) {
  CLI::App app{"Put failed jobs of a study file back to pending, with the jobs blocked behind "
               "them, so that the next vabs local / vabs coordinator on the file runs them "
               "again (after the cause is fixed: a damaged input deleted, space freed).",
               "vabs retry"};
  std::string db, stage, key, store_root;
  bool json = false;
  app.add_option("db", db, "study file (SQLite)")->required();
  app.add_option("--store", store_root,
                 "the study's artifact store, where a deleted (damaged) output is looked for; "
                 "default: the folder \"store\" beside DB");
  app.add_option("--stage", stage, "only failed jobs of this stage (e.g. train_policy)");
  app.add_option("--job", key, "only the failed job whose key starts with this");
  app.add_flag("--json", json, "one JSON object");
  if (int rc = ParseCommandLine(app, argc, argv); rc >= 0) return rc;
  std::error_code ec;
  if (!std::filesystem::is_regular_file(db, ec)) {
    std::fprintf(stderr, "vabs retry: %s: no such study file; pass the --db of a study run\n",
                 db.c_str());
    return 2;
  }
  if (store_root.empty()) store_root = StoreBeside(db);
  // Without the store there is nothing to look in: no output counts as missing.
  const bool have_store = std::filesystem::is_directory(store_root, ec);
  auto output_exists = [&](const std::string& k) {
    std::error_code e;
    return !have_store || std::filesystem::exists(std::filesystem::path(store_root) / k, e);
  };
  auto store = results::StateStore::Open(db);
  Result<results::RetrySummary> summary = store.ok()
                                              ? (*store)->RetryFailed(stage, key, output_exists)
                                              : Result<results::RetrySummary>(store.status());
  if (!summary.ok()) {
    std::fprintf(stderr, "vabs retry: %s\n", summary.status().ToString().c_str());
    return summary.status().code() == StatusCode::kNotFound ? 2 : 1;
  }
  if (json) {
    const nlohmann::json j = {{"failed", summary->failed},
                              {"blocked", summary->blocked},
                              {"missing_outputs", summary->missing},
                              {"keys", summary->keys}};
    std::printf("%s\n", j.dump().c_str());
  } else {
    std::printf("%d failed job%s, %d blocked behind them and %d whose output was missing from "
                "%s are pending again:\n",
                summary->failed, summary->failed == 1 ? "" : "s", summary->blocked,
                summary->missing, store_root.c_str());
    for (const auto& k : summary->keys) std::printf("  %s\n", k.substr(0, 12).c_str());
    std::printf("run the study on %s again (vabs local STUDY --db %s, or vabs coordinator) "
                "to run them\n",
                db.c_str(), db.c_str());
  }
  return 0;
}

int RunPlanCommand(int argc, char** argv) {
  CLI::App app{
      "Print the jobs of each kind of a study and an estimate of their CPU hours, to size an "
      "allocation before submitting. Rates are measured in --from DB where it has finished "
      "jobs of a kind, else static estimates (marked \"estimate\").",
      "vabs plan"};
  app.option_defaults()->always_capture_default();
  std::string spec_path, from;
  bool json = false;
  app.add_option("study", spec_path, "study spec (.textproto)")->required();
  app.add_option("--from", from, "a study file whose finished jobs give measured rates");
  int workers = 0;
  app.add_option("--workers", workers,
                 "also simulate the schedule on this many workers (of --threads each)")
      ->check(CLI::Range(0, 100000));
  int threads = 1;
  app.add_option("--threads", threads,
                 "torch threads of each worker (a job runs 1.43x faster on 2, bench train)")
      ->check(CLI::Range(1, 256));
  app.add_flag("--json", json, "one JSON object");
  if (int rc = ParseCommandLine(app, argc, argv); rc >= 0) return rc;
  auto spec = LoadStudySpec(spec_path);
  if (!spec.ok()) {
    std::fprintf(stderr, "%s\n", spec.status().message().c_str());
    return 2;
  }
  std::map<std::string, Rate> measured;
  std::vector<std::string> measured_configurations;
  if (!from.empty()) {
    results::OpenOptions ro;
    ro.read_only = true;
    auto db = results::Db::Open(from, ro);
    Result<std::map<std::string, Rate>> rates =
        db.ok() ? MeasuredRates(**db, &measured_configurations)
                : Result<std::map<std::string, Rate>>(db.status());
    if (!rates.ok()) {
      std::fprintf(stderr, "vabs plan: --from %s: %s\n", from.c_str(),
                   rates.status().ToString().c_str());
      return 2;
    }
    measured = std::move(rates).value();
  }
  const PlanEstimate plan = EstimatePlan(*spec, measured, workers, threads, measured_configurations);
  if (json)
    std::printf("%s\n", PlanEstimateJson(plan).dump().c_str());
  else
    std::printf("%s", FormatPlanEstimate(plan).c_str());
  return 0;
}

int RunKeygenCommand(int argc, char** argv) { return RunKeygen(argc, argv); }

}  // namespace vabs::coordinator
