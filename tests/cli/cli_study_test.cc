// What a new user trips over with a study file: files that are not vabs's, and the README's
// orchestrator commands as written (local, status, retry, models, report, dashboard, keygen) —
// real `vabs` processes, their exit codes and the words of their messages.
#include <gtest/gtest.h>
#include <sqlite3.h>

#include <nlohmann/json.hpp>
#include <regex>
#include <sstream>

#include "tests/cli/cli_util.h"

namespace vabs::testing {
namespace {

void Sql(const std::string& path, const std::string& sql) {
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open(path.c_str(), &db), SQLITE_OK);
  char* err = nullptr;
  EXPECT_EQ(sqlite3_exec(db, sql.c_str(), nullptr, nullptr, &err), SQLITE_OK) << (err ? err : "");
  sqlite3_free(err);
  sqlite3_close(db);
}

// rgb only: collect_control, train_policy x seeds, evaluate x seeds x densities.
std::string SmallStudy(const std::string& name, const std::string& synthetic, int seeds = 2) {
  std::string seed_list;
  for (int s = 1; s <= seeds; ++s) seed_list += (s > 1 ? ", " : "") + std::to_string(s);
  return "name: \"" + name +
         "\"\nseed: 7\n"
         "collect { town: \"Town01\" weathers: [1, 3] control_frames: 100 }\n"
         "evaluate { town: \"Town02\" weathers: [10, 14] routes: 5 repetitions: 1 }\n"
         "densities: [EMPTY, REGULAR, DENSE]\ntraining_seeds: [" +
         seed_list +
         "]\n"
         "policy { iterations: 10 batch: 4 }\n"
         "variant { name: \"rgb\" rgb {} }\n" +
         synthetic + "\n";
}

// ---- study files that are not vabs's ----

TEST(Cli, ReportAndStatusRefuseAFileThatIsNotSqlite) {
  TempDir dir;
  WriteText(dir / "notdb.txt", "just some text, long enough to be read as a header......\n");
  for (const char* command : {"report", "status", "dashboard"}) {
    const Ran r = Vabs(dir, {command, dir / "notdb.txt"});
    EXPECT_EQ(r.rc, 2) << command;
    EXPECT_HAS(r.err, "notdb.txt is not a vabs study file (not SQLite)");
    EXPECT_LACKS(r.err, "Internal");
  }
}

TEST(Cli, ForeignSqliteFileIsRefusedByReadersAndNotTouchedByLocal) {
  TempDir dir;
  const std::string other = dir / "other.db";
  Sql(other, "CREATE TABLE contacts (name TEXT); INSERT INTO contacts VALUES ('ada');");
  for (const char* command : {"report", "status"}) {
    const Ran r = Vabs(dir, {command, other});
    EXPECT_EQ(r.rc, 2) << command;
    EXPECT_HAS(r.err, "SQLite database of another program");
    EXPECT_LACKS(r.err, "no such table");
  }
  WriteText(dir / "study.textproto", SmallStudy("foreign", "synthetic { kind: NOOP }", 1));
  const Ran local = Vabs(dir, {"local", dir / "study.textproto", "--db", other, "--no-progress"});
  EXPECT_EQ(local.rc, 2);
  EXPECT_HAS(local.err, "another program");
  EXPECT_HAS(local.err, "give --db a new file name");
  // Untouched: still one table, and no lock file left beside it.
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open(other.c_str(), &db), SQLITE_OK);
  sqlite3_stmt* st = nullptr;
  sqlite3_prepare_v2(db, "SELECT count(*) FROM sqlite_master", -1, &st, nullptr);
  ASSERT_EQ(sqlite3_step(st), SQLITE_ROW);
  EXPECT_EQ(sqlite3_column_int(st, 0), 1);
  sqlite3_finalize(st);
  sqlite3_close(db);
  EXPECT_FALSE(std::filesystem::exists(other + ".lock"));
}

// ---- the README's orchestrator commands as written ----

TEST(Cli, LocalCreatesTheFoldersOfDbAndStore) {
  TempDir dir;
  WriteText(dir / "study.textproto", SmallStudy("folders", "synthetic { kind: NOOP }", 1));
  const Ran r =
      Vabs(dir, {"local", dir / "study.textproto", "--workers", "1", "--db",
                 dir / "out/nested/quick.db", "--store", dir / "out/store", "--no-progress"});
  EXPECT_EQ(r.rc, 0) << r.err;
  EXPECT_TRUE(std::filesystem::exists(dir / "out/nested/quick.db"));
  EXPECT_TRUE(std::filesystem::is_directory(dir / "out/store"));
}

TEST(Cli, LocalKeepsItsStoreBesideTheDbByDefault) {
  TempDir dir;
  WriteText(dir / "study.textproto", SmallStudy("beside", "synthetic { kind: HASH_CHAIN iterations: 10 }", 1));
  const Ran r = Vabs(dir, {"local", dir / "study.textproto", "--workers", "1", "--db",
                           dir / "out/beside.db", "--no-progress"});
  EXPECT_EQ(r.rc, 0) << r.err;
  // Every job's result was published there, so a new file over the same store reuses them.
  EXPECT_TRUE(std::filesystem::is_directory(dir / "out/store"));
  int results = 0;
  for (const auto& e : std::filesystem::directory_iterator(dir / "out/store")) {
    results += std::filesystem::exists(e.path() / "result.pb");
  }
  EXPECT_EQ(results, 5);  // collect, train_policy, an evaluation per density
}

TEST(Cli, ModelsListsEveryTrainedPolicyWithItsPath) {
  TempDir dir;
  WriteText(dir / "study.textproto", SmallStudy("models", "synthetic { kind: NOOP }", 2));
  ASSERT_EQ(Vabs(dir, {"local", dir / "study.textproto", "--workers", "1", "--db", dir / "m.db",
                       "--no-progress"})
                .rc,
            0);
  const Ran json = Vabs(dir, {"models", dir / "m.db", "--json"});
  ASSERT_EQ(json.rc, 0) << json.err;
  std::istringstream lines(json.out);
  std::string line;
  std::vector<nlohmann::json> models;
  while (std::getline(lines, line)) models.push_back(nlohmann::json::parse(line));
  ASSERT_EQ(models.size(), 2u) << json.out;
  for (int i = 0; i < 2; ++i) {
    EXPECT_EQ(models[i]["kind"], "policy");
    EXPECT_EQ(models[i]["variant"], "rgb");
    EXPECT_EQ(models[i]["training_seed"], i + 1);
    EXPECT_EQ(models[i]["path"],
              dir / ("store/" + models[i]["key"].get<std::string>() + "/policy.ckpt"));
  }
  const Ran text = Vabs(dir, {"models", dir / "m.db"});
  EXPECT_EQ(text.rc, 0);
  EXPECT_HAS(text.out, "policy      rgb         1  " + dir / "store/");
  EXPECT_EQ(Vabs(dir, {"models", dir / "none.db"}).rc, 2);
}

TEST(Cli, ProgressIntoAFileIsTimestampedLinesNotABar) {
  TempDir dir;
  WriteText(dir / "study.textproto", SmallStudy("log", "synthetic { kind: NOOP }", 1));
  const Ran r = Vabs(dir, {"local", dir / "study.textproto", "--workers", "1", "--db",
                           dir / "log.db"});
  ASSERT_EQ(r.rc, 0) << r.err;
  static const std::regex kLine(R"(^\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ \d+ done / )");
  int lines = 0;
  std::istringstream err(r.err);
  for (std::string line; std::getline(err, line);) lines += std::regex_search(line, kLine);
  EXPECT_GE(lines, 2) << r.err;  // the first update and the last
  EXPECT_LACKS(r.err, "[#");
  EXPECT_HAS(r.err, "Z 5 done / 0 running / 0 queued / 0 failed / 5 total");
}

TEST(Cli, ABadSpecCreatesNoFolders) {
  // A bad study spec stops before anything starts: no folder of --db or --store is made.
  TempDir dir;
  WriteText(dir / "bad.textproto", "name: \"bad\"\nseed: 1\ntraining_seeds: [-1, 2]\n");
  for (const char* command : {"local", "coordinator"}) {
    const Ran r = Vabs(dir, {command, dir / "bad.textproto", "--db", dir / "out/a.db", "--store",
                             dir / "store"});
    EXPECT_EQ(r.rc, 2) << command;
    EXPECT_HAS(r.err, "bad.textproto:3:18: field training_seeds");
    EXPECT_FALSE(std::filesystem::exists(dir / "out")) << command;
    EXPECT_FALSE(std::filesystem::exists(dir / "store")) << command;
  }
}

TEST(Cli, StatusSaysWhoHoldsTheFileAndHowManyMoreFailed) {
  TempDir dir;
  // 4 seeds x 3 densities x 1 split = 12 evaluate jobs, all failing: more than the 10 listed.
  WriteText(dir / "study.textproto",
            SmallStudy("failing", "synthetic { kind: NOOP fail_stages: [\"evaluate\"] }", 4));
  const std::string db = dir / "study.db";
  const Ran local =
      Vabs(dir, {"local", dir / "study.textproto", "--workers", "1", "--db", db, "--no-progress"});
  EXPECT_EQ(local.rc, 1) << local.err;  // the study has failed jobs
  // A job whose last attempt resumed from a checkpoint is listed with the step.
  Sql(db, "INSERT INTO job_metrics(job_key, name, value) SELECT key, 'resumed_from', 480 FROM "
          "jobs WHERE stage = 'train_policy' ORDER BY rowid LIMIT 1");
  Ran status = Vabs(dir, {"status", db});
  EXPECT_EQ(status.rc, 0) << status.err;
  EXPECT_HAS(status.out, "... and 2 more failed jobs");
  EXPECT_HAS(status.out, "vabs retry " + db + " runs the failed jobs again");
  EXPECT_HAS(status.out, "(train_policy): from its checkpoint at step 480");
  Ran json = Vabs(dir, {"status", db, "--json"});
  const auto j = nlohmann::json::parse(json.out);
  EXPECT_EQ(j["studies"][0]["failures_total"], 12);
  ASSERT_EQ(j["studies"][0]["resumed"].size(), 1u);
  EXPECT_EQ(j["studies"][0]["resumed"][0]["resumed_from"], 480);
  EXPECT_EQ(j["coordinator"]["running"], false);

  // A coordinator that stopped without cleaning up (as after kill -9): rows say "running".
  Sql(db, "UPDATE jobs SET state = 'running' WHERE stage = 'train_policy'");
  status = Vabs(dir, {"status", db});
  EXPECT_HAS(status.out, "coordinator: none holds this file");
  EXPECT_HAS(status.out, "the 4 jobs shown running were left by a coordinator that stopped");

  // A live coordinator holds the flock on <db>.lock: status names its pid.
  Process coordinator({"coordinator", dir / "study.textproto", "--db", db, "--bind",
                       "tcp://127.0.0.1:*", "--endpoint-file", dir / "ep"},
                      dir / "coordinator.out");
  ASSERT_FALSE(WaitForEndpoint(dir / "ep").empty()) << coordinator.err();
  status = Vabs(dir, {"status", db});
  EXPECT_HAS(status.out, "coordinator: running (pid " + std::to_string(coordinator.pid()) + ")");
  EXPECT_LACKS(status.out, "none holds");
  coordinator.Signal(SIGTERM);
  coordinator.Wait();
}

int64_t QueryCount(const std::string& path, const std::string& sql) {
  sqlite3* db = nullptr;
  int64_t n = -1;
  if (sqlite3_open_v2(path.c_str(), &db, SQLITE_OPEN_READONLY, nullptr) == SQLITE_OK) {
    sqlite3_stmt* st = nullptr;
    if (sqlite3_prepare_v2(db, sql.c_str(), -1, &st, nullptr) == SQLITE_OK &&
        sqlite3_step(st) == SQLITE_ROW) {
      n = sqlite3_column_int64(st, 0);
    }
    sqlite3_finalize(st);
  }
  sqlite3_close(db);
  return n;
}

// Failed work is retried on the same file: the failed jobs, those blocked behind them, and a
// done input whose (damaged) output was deleted run again, and every attempt stays on record.
TEST(Cli, RetryRunsFailedJobsAgainOnTheSameFile) {
  TempDir dir;
  WriteText(dir / "study.textproto",
            SmallStudy("retry", "synthetic { kind: HASH_CHAIN iterations: 10 fail_stages: "
                                "[\"train_policy\"] }", 2));
  const std::string db = dir / "study.db";
  const std::vector<std::string> local = {"local", dir / "study.textproto", "--workers", "1",
                                          "--db", db, "--no-progress"};
  Ran run = Vabs(dir, local);
  EXPECT_EQ(run.rc, 1) << run.err;
  EXPECT_HAS(run.err, "vabs retry " + db);
  // 2 train_policy jobs failed; 6 evaluations (2 seeds x 3 densities) blocked behind them.
  EXPECT_EQ(QueryCount(db, "SELECT count(*) FROM jobs WHERE state='failed'"), 8);
  const std::string attempts_sql =
      "SELECT count(*) FROM job_attempts a JOIN jobs j ON j.id=a.job_id WHERE "
      "j.stage='train_policy'";
  const int64_t first_attempts = QueryCount(db, attempts_sql);
  const int64_t first_failures = QueryCount(db, "SELECT sum(failures) FROM jobs");
  EXPECT_GE(first_attempts, 2);

  Ran none = Vabs(dir, {"retry", db, "--stage", "collect_control"});
  EXPECT_EQ(none.rc, 2);
  EXPECT_HAS(none.err, "no failed job of stage \"collect_control\"");

  // The control set is deleted as if damaged: it is upstream of the failed jobs.
  const std::string control_key = [&] {
    sqlite3* h = nullptr;
    sqlite3_open(db.c_str(), &h);
    sqlite3_stmt* st = nullptr;
    sqlite3_prepare_v2(h, "SELECT key FROM jobs WHERE stage='collect_control'", -1, &st, nullptr);
    std::string k = sqlite3_step(st) == SQLITE_ROW
                        ? reinterpret_cast<const char*>(sqlite3_column_text(st, 0))
                        : "";
    sqlite3_finalize(st);
    sqlite3_close(h);
    return k;
  }();
  ASSERT_FALSE(control_key.empty());
  std::filesystem::remove_all(dir / ("store/" + control_key));

  Ran retry = Vabs(dir, {"retry", db, "--json"});
  ASSERT_EQ(retry.rc, 0) << retry.err;
  const auto j = nlohmann::json::parse(retry.out);
  EXPECT_EQ(j["failed"], 2);
  EXPECT_EQ(j["blocked"], 6);
  EXPECT_EQ(j["missing_outputs"], 1);
  EXPECT_EQ(QueryCount(db, "SELECT count(*) FROM jobs WHERE state='pending'"), 9);
  EXPECT_EQ(QueryCount(db, "SELECT count(*) FROM studies WHERE finished_at IS NULL"), 1);

  run = Vabs(dir, local);
  EXPECT_EQ(run.rc, 1) << run.err;  // train_policy fails by design, again
  EXPECT_TRUE(std::filesystem::exists(dir / ("store/" + control_key + "/result.pb")));
  // The attempts of both runs are on record; the failure counts started again from zero.
  EXPECT_EQ(QueryCount(db, attempts_sql), 2 * first_attempts);
  EXPECT_EQ(QueryCount(db, "SELECT sum(failures) FROM jobs"), first_failures);
  EXPECT_EQ(QueryCount(db, "SELECT count(*) FROM jobs WHERE stage='collect_control' AND "
                           "state='done'"), 1);
}

TEST(Cli, AFileHoldsOneStudy) {
  // A second study on a file would merge into the first's tables: refused before any job
  // runs, naming both studies and the fix; the first study's file is left as it was.
  TempDir dir;
  const std::string db = dir / "one.db";
  WriteText(dir / "alpha.textproto", SmallStudy("alpha", "synthetic { kind: NOOP }", 1));
  WriteText(dir / "beta.textproto", SmallStudy("beta", "synthetic { kind: NOOP }", 1));
  const Ran alpha = Vabs(dir, {"local", dir / "alpha.textproto", "--workers", "1", "--db", db,
                               "--no-progress"});
  ASSERT_EQ(alpha.rc, 0) << alpha.err;
  const Ran before = Vabs(dir, {"report", db, "--json"});
  for (const char* command : {"local", "coordinator"}) {
    std::vector<std::string> args = {command, dir / "beta.textproto", "--db", db};
    if (std::string(command) == "local") args.push_back("--no-progress");
    if (std::string(command) == "coordinator") {
      for (const char* a : {"--bind", "tcp://127.0.0.1:*", "--linger", "0"}) args.push_back(a);
    }
    const Ran beta = Vabs(dir, args);
    EXPECT_EQ(beta.rc, 2) << command << ": " << beta.err;
    EXPECT_HAS(beta.err, "holds study \"alpha\"");
    EXPECT_HAS(beta.err, "cannot also hold study \"beta\"");
    EXPECT_HAS(beta.err, "a new --db, e.g. --db " + (dir / "beta.db"));
  }
  EXPECT_EQ(Vabs(dir, {"report", db, "--json"}).out, before.out);
  // The first study resumes on its file as before (nothing left to run).
  EXPECT_EQ(Vabs(dir, {"local", dir / "alpha.textproto", "--workers", "1", "--db", db,
                       "--no-progress"}).rc,
            0);
}

TEST(Cli, ReportRefusesJsonWithFormat) {
  TempDir dir;
  const Ran r = Vabs(dir, {"report", dir / "any.db", "--json", "--format", "latex"});
  EXPECT_EQ(r.rc, 2);
  EXPECT_TRUE(Has(r.err, "--json excludes --format") || Has(r.err, "--format excludes --json"))
      << r.err;
}

TEST(Cli, DashboardOnAllInterfacesWarns) {
  TempDir dir;
  WriteText(dir / "s.textproto", SmallStudy("dash", "synthetic { kind: NOOP }", 1));
  ASSERT_EQ(Vabs(dir, {"local", dir / "s.textproto", "--workers", "1", "--db", dir / "d.db",
                       "--no-progress"})
                .rc,
            0);
  Process dashboard({"dashboard", dir / "d.db", "--http", "0.0.0.0:0"}, dir / "dashboard.out");
  EXPECT_TRUE(WaitFor([&] { return Has(dashboard.out(), "dashboard: http://"); }))
      << dashboard.err();
  EXPECT_HAS(dashboard.err(), "reachable from the network without authentication");
  dashboard.Signal(SIGTERM);
  EXPECT_EQ(dashboard.Wait(), 0);
}

TEST(Cli, PublicKeyGivenAsSecretIsNamedBeforeItsMode) {
  TempDir dir;
  ASSERT_EQ(Vabs(dir, {"keygen", "--out", dir / "keys", "--name", "coordinator"}).rc, 0);
  ASSERT_EQ(Vabs(dir, {"keygen", "--out", dir / "keys", "--name", "w", "--allow-list",
                       dir / "keys/allowed"})
                .rc,
            0);
  WriteText(dir / "s.textproto", SmallStudy("keys", "synthetic { kind: NOOP }", 1));
  const Ran r = Vabs(
      dir, {"coordinator", dir / "s.textproto", "--db", dir / "k.db", "--bind", "tcp://127.0.0.1:*",
            "--curve-secret", dir / "keys/coordinator.pub", "--allow-list", dir / "keys/allowed"});
  EXPECT_NE(r.rc, 0);
  EXPECT_HAS(r.err, "this is a public key file, expected the secret one");
  EXPECT_LACKS(r.err, "chmod");
}

}  // namespace
}  // namespace vabs::testing
