// `vabs report` and `vabs dashboard`: the study file's tables for people and for tools.
#include "results/commands.h"

#include <CLI/CLI.hpp>
#include <csignal>
#include <cstdio>
#include <iostream>

#include "results/cost_table.h"
#include "results/dashboard.h"
#include "results/report.h"
#include "shared/textproto.h"

namespace vabs::results {
namespace {

int Fail(const char* command, const Status& status) {
  std::fprintf(stderr, "vabs %s: %s\n", command, status.ToString().c_str());
  const bool user_error = status.code() == StatusCode::kNotFound ||
                          status.code() == StatusCode::kInvalidArgument ||
                          status.code() == StatusCode::kFailedPrecondition;
  return user_error ? 2 : 1;
}

// "HOST:PORT" -> (host, port). Port 0 asks for an ephemeral port.
Status ParseHostPort(const std::string& text, std::string* host, int* port) {
  const auto colon = text.rfind(':');
  if (colon == std::string::npos || colon == 0) {
    return Status::InvalidArgument("--http \"" + text +
                                   "\": expected HOST:PORT, e.g. "
                                   "127.0.0.1:8080 (port 0 = any free port)");
  }
  *host = text.substr(0, colon);
  try {
    size_t used = 0;
    *port = std::stoi(text.substr(colon + 1), &used);
    if (used != text.size() - colon - 1 || *port < 0 || *port > 65535) throw std::out_of_range("");
  } catch (const std::exception&) {
    return Status::InvalidArgument("--http \"" + text + "\": port must be 0..65535");
  }
  return Status::Ok();
}

}  // namespace

int RunReportCommand(int argc, char** argv) {
  CLI::App app{
      "Print the study's tables: Table I (annotation cost), Table II (per-seed "
      "success, mean / std / CV / 95% CI), the comparison of each variant with the first, "
      "Table III (evaluation repetitions) and the success / collision / timeout breakdown.",
      "vabs report"};
  app.option_defaults()->always_capture_default();
  std::string db_path, format = "md", html_path;
  bool json_lines = false, upgrade = false;
  std::vector<std::string> compare;
  app.add_option("db", db_path, "study file (SQLite)")->required();
  auto* format_option = app.add_option("--format", format, "md | latex | csv")
                            ->check(CLI::IsMember({"md", "latex", "csv"}));
  // --json is a format of its own: asking for two is refused rather than one ignored.
  app.add_flag("--json", json_lines, "print the table rows as JSON lines instead of --format")
      ->excludes(format_option);
  app.add_option("--compare", compare,
                 "only compare variant A with B: per density the difference of mean success "
                 "with Welch and bootstrap 95% intervals, P(A > B) and the seeds needed")
      ->expected(2)
      ->type_name("A B");
  app.add_option("--html", html_path, "also write a self-contained HTML page with charts");
  app.add_flag("--upgrade", upgrade,
               "migrate an older study file to this vabs's schema first (no coordinator may "
               "be running on it)");
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == 0 ? 0 : 2;
  }

  if (upgrade) {
    OpenOptions writer;
    writer.create = false;
    auto db = Db::Open(db_path, writer);
    if (!db.ok()) return Fail("report", db.status());
  }
  auto db = OpenStudyForReading(db_path);
  if (!db.ok()) return Fail("report", db.status());
  auto report = compare.empty() ? BuildReport(**db)
                                : BuildComparisonReport(**db, compare[0], compare[1]);
  if (!report.ok()) return Fail("report", report.status().WithContext(db_path));

  if (json_lines) {
    std::cout << RenderJsonLines(*report);
  } else if (format == "latex") {
    std::cout << RenderLatex(*report);
  } else if (format == "csv") {
    std::cout << RenderCsv(*report);
  } else {
    std::cout << RenderMarkdown(*report);
  }
  if (!html_path.empty()) {
    Status s = WriteFileAtomic(html_path, RenderHtmlPage(*report));
    if (!s.ok()) return Fail("report", s.WithContext("--html " + html_path));
  }
  return 0;
}

int RunDashboardCommand(int argc, char** argv) {
  CLI::App app{
      "Serve the dashboard of a study file (progress, tables, charts) over HTTP "
      "until SIGINT / SIGTERM.",
      "vabs dashboard"};
  app.option_defaults()->always_capture_default();
  std::string db_path, http = "127.0.0.1:8080";
  int poll_ms = 2000;
  app.add_option("db", db_path, "study file (SQLite)")->required();
  app.add_option("--http", http,
                 "HOST:PORT to listen on; loopback unless told otherwise (another host is "
                 "warned about: the dashboard has no authentication); port 0 = any free port "
                 "(the URL is printed)");
  app.add_option("--poll-ms", poll_ms, "page refresh period")->check(CLI::Range(100, 600000));
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == 0 ? 0 : 2;
  }
  DashboardOptions options;
  options.poll_ms = poll_ms;
  if (Status s = ParseHostPort(http, &options.host, &options.port); !s.ok()) {
    return Fail("dashboard", s);
  }
  // Refuse a file that cannot be read now rather than serving errors.
  if (auto db = OpenStudyForReading(db_path); !db.ok()) return Fail("dashboard", db.status());

  // Block the stop signals in every thread, then wait for one here.
  sigset_t stop_signals;
  sigemptyset(&stop_signals);
  sigaddset(&stop_signals, SIGINT);
  sigaddset(&stop_signals, SIGTERM);
  pthread_sigmask(SIG_BLOCK, &stop_signals, nullptr);

  DashboardServer server(db_path, options);
  auto port = server.Start();
  if (!port.ok()) return Fail("dashboard", port.status());
  std::printf("dashboard: %s\n", server.url().c_str());
  std::fflush(stdout);
  int signal = 0;
  sigwait(&stop_signals, &signal);
  server.Stop();
  return 0;
}

int RunCostCommand(int argc, char** argv) {
  CLI::App app{
      "Print Table I (what annotating each variant's perception training set costs) for the "
      "variants of a study spec, and the paper's five reference rows.",
      "vabs cost"};
  std::string study_path;
  bool json_lines = false;
  app.add_option("study", study_path, "study spec (.textproto)")->required();
  app.add_flag("--json", json_lines,
               "one JSON object per row: {\"table\": \"cost\" | \"cost_paper\", ...}");
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == 0 ? 0 : 2;
  }
  proto::StudySpec spec;
  Status loaded = LoadTextProto(study_path, &spec);
  if (!loaded.ok()) return Fail("cost", loaded);
  auto report = BuildCostReport(spec, study_path);
  if (!report.ok()) return Fail("cost", report.status());
  std::cout << (json_lines ? RenderJsonLines(*report) : RenderMarkdown(*report));
  return 0;
}

}  // namespace vabs::results
