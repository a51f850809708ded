// `vabs report`, `vabs dashboard`, `vabs cost`, `vabs models`: the study file's tables for
// people and for tools.
#include "results/commands.h"

#include <CLI/CLI.hpp>
#include <algorithm>
#include <csignal>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <nlohmann/json.hpp>
#include <set>

#include "results/cost_table.h"
#include "results/dashboard.h"
#include "results/report.h"
#include "shared/textproto.h"
#include "shared/command_line.h"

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
  std::string other_path;
  app.add_option("db", db_path, "study file (SQLite)")->required();
  app.add_option("other", other_path,
                 "a second study file: compare every variant both files hold, this file's "
                 "seeds against the other's (difference of means, Welch and bootstrap 95% CI)");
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
  if (int rc = ParseCommandLine(app, argc, argv); rc >= 0) return rc;

  if (upgrade) {
    OpenOptions writer;
    writer.create = false;
    auto db = Db::Open(db_path, writer);
    if (!db.ok()) return Fail("report", db.status());
  }
  auto db = OpenStudyForReading(db_path);
  if (!db.ok()) return Fail("report", db.status());
  std::unique_ptr<Db> other;
  if (!other_path.empty()) {
    if (!compare.empty()) {
      return Fail("report", Status::InvalidArgument(
                                "--compare takes variants of one file; with two files every "
                                "shared variant is compared, so drop --compare or the second file"));
    }
    auto o = OpenStudyForReading(other_path);
    if (!o.ok()) return Fail("report", o.status());
    other = std::move(o).value();
  }
  auto report = other ? BuildFilesComparisonReport(**db, *other, db_path, other_path)
                : compare.empty() ? BuildReport(**db)
                                  : BuildComparisonReport(**db, compare[0], compare[1]);
  if (!report.ok()) {
    // Name the file once: most errors of the study file name it already.
    const Status& s = report.status();
    return Fail("report", s.message().find(db_path) == std::string::npos ? s.WithContext(db_path)
                                                                           : s);
  }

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
  if (int rc = ParseCommandLine(app, argc, argv); rc >= 0) return rc;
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
  if (int rc = ParseCommandLine(app, argc, argv); rc >= 0) return rc;
  proto::StudySpec spec;
  Status loaded = LoadTextProto(study_path, &spec);
  if (!loaded.ok()) return Fail("cost", loaded);
  auto report = BuildCostReport(spec, study_path);
  if (!report.ok()) return Fail("cost", report.status());
  std::cout << (json_lines ? RenderJsonLines(*report) : RenderMarkdown(*report));
  return 0;
}

int RunModelsCommand(int argc, char** argv) {
  CLI::App app{
      "List the trained models of a study file: the policy of every variant and training seed, "
      "and each variant's perception net, with the path of its model file in the store.",
      "vabs models"};
  app.option_defaults()->always_capture_default();
  std::string db_path, store;
  bool json_lines = false;
  app.add_option("db", db_path, "study file (SQLite)")->required();
  app.add_option("--store", store,
                 "the study's artifact store (default: the folder \"store\" beside the study "
                 "file, where `vabs local` puts it)");
  app.add_flag("--json", json_lines, "one JSON object per model");
  if (int rc = ParseCommandLine(app, argc, argv); rc >= 0) return rc;
  if (store.empty()) store = (std::filesystem::path(db_path).parent_path() / "store").string();
  auto db = OpenStudyForReading(db_path);
  if (!db.ok()) return Fail("models", db.status());
  auto st = (*db)->Prepare(
      "SELECT stage, variant, training_seed, key FROM jobs WHERE state = 'done' AND stage IN "
      "('train_policy', 'train_perception') ORDER BY variant, stage DESC, training_seed, id");
  if (!st.ok()) return Fail("models", st.status());
  struct Model {
    std::string kind, variant, seed, key, path;
    bool exists;
  };
  std::vector<Model> models;
  while (true) {
    auto row = st->Step();
    if (!row.ok()) return Fail("models", row.status());
    if (!*row) break;
    Model m;
    m.kind = st->ColumnText(0) == "train_policy" ? "policy" : "perception";
    m.variant = st->ColumnText(1);
    m.seed = st->ColumnIsNull(2) ? "-" : std::to_string(st->ColumnInt(2));
    m.key = st->ColumnText(3);
    m.path = (std::filesystem::path(store) / m.key / (m.kind + ".ckpt")).string();
    std::error_code ec;
    m.exists = std::filesystem::exists(m.path, ec);
    models.push_back(std::move(m));
  }
  if (json_lines) {
    for (const auto& m : models) {
      nlohmann::json j = {{"kind", m.kind}, {"variant", m.variant}, {"key", m.key},
                          {"path", m.path}, {"exists", m.exists}};
      j["training_seed"] = m.seed == "-" ? nlohmann::json(nullptr) : nlohmann::json(std::stoll(m.seed));
      std::printf("%s\n", j.dump().c_str());
    }
    return 0;
  }
  size_t variant_w = 7;
  for (const auto& m : models) variant_w = std::max(variant_w, m.variant.size());
  std::printf("%-10s  %-*s  %4s  %s\n", "model", static_cast<int>(variant_w), "variant", "seed",
              "path");
  for (const auto& m : models) {
    std::printf("%-10s  %-*s  %4s  %s%s\n", m.kind.c_str(), static_cast<int>(variant_w),
                m.variant.c_str(), m.seed.c_str(), m.path.c_str(),
                m.exists ? "" : "  (not in this store; give --store)");
  }
  if (models.empty()) std::printf("no trained model in %s yet\n", db_path.c_str());
  return 0;
}

namespace {

// A CSV field (RFC 4180): quoted when it holds a comma, a quote or a line break.
std::string CsvField(const std::string& v) {
  if (v.find_first_of(",\"\n\r") == std::string::npos) return v;
  std::string q = "\"";
  for (char c : v) q += c == '"' ? std::string("\"\"") : std::string(1, c);
  return q + "\"";
}

// Prints every row of `sql` as CSV with a header line, or as JSON lines with typed values.
// Columns named in `unsigned_columns` hold uint64 values stored as SQLite's signed integers.
Status PrintRows(Db& db, const std::string& sql, bool json_lines,
                 const std::set<std::string>& unsigned_columns,
                 const std::set<std::string>& text_columns) {
  VABS_ASSIGN_OR_RETURN(Statement st, db.Prepare(sql));
  std::vector<std::string> names;
  for (int c = 0; c < st.ColumnCount(); ++c) names.push_back(st.ColumnName(c));
  if (!json_lines) {
    for (size_t c = 0; c < names.size(); ++c) std::printf("%s%s", c ? "," : "", names[c].c_str());
    std::printf("\n");
  }
  while (true) {
    VABS_ASSIGN_OR_RETURN(bool row, st.Step());
    if (!row) break;
    nlohmann::json j = nlohmann::json::object();
    std::string line;
    for (int c = 0; c < static_cast<int>(names.size()); ++c) {
      std::string text;
      nlohmann::json value;
      if (st.ColumnIsNull(c)) {
        value = nullptr;
      } else if (unsigned_columns.count(names[c])) {
        const uint64_t u = static_cast<uint64_t>(st.ColumnInt(c));
        text = std::to_string(u);
        value = u;
      } else if (text_columns.count(names[c])) {
        text = st.ColumnText(c);
        value = text;
      } else {
        text = st.ColumnText(c);
        value = st.ColumnDouble(c);
        if (text.find_first_of(".eE") == std::string::npos) value = st.ColumnInt(c);
      }
      j[names[c]] = value;
      line += (c ? "," : "") + CsvField(text);
    }
    std::printf("%s\n", json_lines ? j.dump().c_str() : line.c_str());
  }
  return Status::Ok();
}

}  // namespace

int RunExportCommand(int argc, char** argv) {
  CLI::App app{
      "Export a study file's results as tidy rows with a header (CSV) or JSON lines, one "
      "observation per row, for pandas, R or a spreadsheet.",
      "vabs export"};
  std::string db_path;
  bool episodes = false, seeds = false, csv = false, json_lines = false;
  app.add_option("db", db_path, "study file (SQLite)")->required();
  auto* episodes_flag = app.add_flag(
      "--episodes", episodes,
      "one row per evaluated episode; `vabs drive STORE/<policy_key>/policy.ckpt --town T "
      "--weather W --density D --route R --seed <eval_seed>` drives it again");
  auto* seeds_flag = app.add_flag("--seeds", seeds,
                                  "one row per trained model and condition: rates (%) over its "
                                  "evaluation repetitions");
  episodes_flag->excludes(seeds_flag);
  auto* csv_flag = app.add_flag("--csv", csv, "CSV with a header line (the default)");
  app.add_flag("--json", json_lines, "JSON lines instead of CSV")->excludes(csv_flag);
  if (int rc = ParseCommandLine(app, argc, argv); rc >= 0) return rc;
  if (!episodes && !seeds) {
    return Fail("export", Status::InvalidArgument("say what to export: --episodes or --seeds"));
  }
  auto db = OpenStudyForReading(db_path);
  if (!db.ok()) return Fail("export", db.status());
  // The study that planned the row's job; a file written without study_jobs rows: its study.
  const std::string study =
      "coalesce((SELECT s.name FROM study_jobs sj JOIN studies s ON s.id = sj.study_id"
      " WHERE sj.job_key = %s ORDER BY s.id LIMIT 1),"
      " (SELECT name FROM studies ORDER BY id LIMIT 1)) AS study";
  auto study_of = [&](const std::string& key) {
    std::string q = study;
    q.replace(q.find("%s"), 2, key);
    return q;
  };
  const std::set<std::string> text = {"study",   "variant", "town",       "weather_split",
                                      "density", "outcome", "policy_key", "job_key",
                                      "state_hash"};
  Status s;
  if (episodes) {
    s = PrintRows(**db,
                  "SELECT " + study_of("e.job_key") +
                      ", e.variant, e.training_seed, e.town, e.weather_split, e.weather,"
                      " e.density, e.repetition, e.route, e.outcome, e.steps, e.distance_m,"
                      " e.route_length_m, e.red_lights, e.hit_while_stopped,"
                      " e.seed AS episode_seed, j.seed AS eval_seed,"
                      " (SELECT input_key FROM job_inputs i WHERE i.job_key = e.job_key"
                      " ORDER BY input_key LIMIT 1) AS policy_key,"
                      " e.state_hash, e.job_key FROM episodes e LEFT JOIN jobs j ON j.key = e.job_key"
                      " ORDER BY e.id",
                  json_lines, {"episode_seed", "eval_seed"}, text);
  } else {
    s = PrintRows(**db,
                  "SELECT (SELECT name FROM studies ORDER BY id LIMIT 1) AS study, variant,"
                  " training_seed, town, weather_split, density, repetitions, episodes, success,"
                  " collision, collision_vehicle, collision_pedestrian, collision_static, timeout"
                  " FROM seed_rates ORDER BY variant, training_seed, town, weather_split, density",
                  json_lines, {}, text);
  }
  if (!s.ok()) return Fail("export", s);
  return 0;
}

}  // namespace vabs::results
