// What a new user trips over: every error path of the vabs binary as a user meets it — real
// `vabs` processes, their exit codes and the words of their messages — and the documented
// commands as written.
#include <gtest/gtest.h>
#include <jpeglib.h>
#include <sqlite3.h>

#include <cstdio>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/videoio.hpp>
#include <regex>
#include <sstream>

#include "tests/e2e/process.h"

namespace vabs::testing {
namespace {

struct Ran {
  int rc = -1;
  std::string out, err;
};

// Runs `vabs ARGS...` to its end.
Ran Vabs(const TempDir& dir, const std::vector<std::string>& args,
         std::chrono::milliseconds timeout = std::chrono::seconds(60)) {
  static int n = 0;
  const std::string out = dir / ("run" + std::to_string(n++) + ".out");
  Process p(args, out);
  Ran r;
  r.rc = p.Wait(timeout);
  r.out = p.out();
  r.err = p.err();
  return r;
}

bool Has(const std::string& text, const std::string& part) {
  return text.find(part) != std::string::npos;
}

#define EXPECT_HAS(text, part) \
  EXPECT_TRUE(Has(text, part)) << "missing \"" << (part) << "\" in:\n" << (text)
#define EXPECT_LACKS(text, part) \
  EXPECT_FALSE(Has(text, part)) << "unexpected \"" << (part) << "\" in:\n" << (text)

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

// ---- usage and dispatch ----

TEST(Cli, MainUsageListsEverySimCommand) {
  TempDir dir;
  const Ran r = Vabs(dir, {"--help"});
  EXPECT_EQ(r.rc, 0);
  EXPECT_HAS(r.out, "episode, nocrash, map, routes, render, video");
}

TEST(Cli, BenchWithoutANameListsTheBenchmarks) {
  TempDir dir;
  for (const auto& args : {std::vector<std::string>{"bench"}, {"bench", "-h"}, {"bench", "foo"}}) {
    const Ran r = Vabs(dir, args);
    const std::string& text = args.size() == 2 && args[1] == "-h" ? r.out : r.err;
    EXPECT_EQ(r.rc, args.size() == 2 && args[1] == "-h" ? 0 : 2) << args.back();
    for (const char* name : {"dispatch", "sim", "render"}) EXPECT_HAS(text, name);
    EXPECT_LACKS(r.out + r.err, "not built yet");
  }
  EXPECT_HAS(Vabs(dir, {"bench", "foo"}).err, "unknown benchmark \"foo\"");
}

TEST(Cli, HelpShowsDefaults) {
  TempDir dir;
  const Ran coordinator = Vabs(dir, {"coordinator", "--help"});
  EXPECT_EQ(coordinator.rc, 0);
  EXPECT_HAS(coordinator.out, "tcp://127.0.0.1:5555");  // the default bind is loopback
  EXPECT_HAS(Vabs(dir, {"dashboard", "--help"}).out, "127.0.0.1:8080");
  EXPECT_HAS(Vabs(dir, {"sim", "episode", "--help"}).out, "Town02");
}

TEST(Cli, VersionAndHelpOfEveryCommand) {
  TempDir dir;
  const Ran version = Vabs(dir, {"--version"});
  EXPECT_EQ(version.rc, 0);
  EXPECT_EQ(version.out.rfind("vabs 0.", 0), 0u) << version.out;
  EXPECT_HAS(Vabs(dir, {"--help"}).out, "--version");
  // --help exits 0, and its usage line names the command as a user types it.
  for (const auto& command :
       std::vector<std::vector<std::string>>{{"local"}, {"coordinator"}, {"worker"}, {"status"},
                                             {"plan"}, {"report"}, {"dashboard"}, {"cost"},
                                             {"keygen"}, {"drive"}, {"retry"},
                                             {"bench", "dispatch"},
                                             {"bench", "sim"}, {"bench", "render"},
                                             {"bench", "train"}, {"bench", "eval"},
                                             {"bench", "perception"}, {"bench", "collect"}}) {
    std::vector<std::string> args = command;
    args.push_back("--help");
    const Ran r = Vabs(dir, args);
    std::string name = "vabs";
    for (const auto& a : command) name += " " + a;
    EXPECT_EQ(r.rc, 0) << name << "\n" << r.err;
    EXPECT_HAS(r.out, "Usage: " + name + " ");
  }
  // The top-level help lists every benchmark.
  EXPECT_HAS(Vabs(dir, {"--help"}).out, "perception, collect");
}

TEST(Cli, NumericOptionsShowTheirDefaultAndRange) {
  TempDir dir;
  const Ran worker = Vabs(dir, {"worker", "--help"});
  EXPECT_HAS(worker.out, "--threads INT:INT in [1 - 256]=1");
  EXPECT_HAS(worker.out, "--device TEXT=cpu");
  const Ran local = Vabs(dir, {"local", "--help"});
  EXPECT_HAS(local.out, "0 = auto: 32 s + twice the liveness window");
  EXPECT_HAS(local.out, "beside --db");
  EXPECT_HAS(Vabs(dir, {"bench", "perception", "--help"}).out, "--infer-batch INT:INT in [1 - 1024]=64");
  EXPECT_HAS(Vabs(dir, {"bench", "train", "--help"}).out, "--iterations INT:INT in [1 - 1000000]=30");
  EXPECT_HAS(Vabs(dir, {"bench", "collect", "--help"}).out, "--width INT:INT in [16 - 2048]=200");
  EXPECT_HAS(Vabs(dir, {"bench", "eval", "--help"}).out,
             "--variant TEXT:{priv,std,hybrid}=priv");
  // A bad value is a usage error (2), from every bench as from every command.
  EXPECT_EQ(Vabs(dir, {"bench", "eval", "--episodes", "0"}).rc, 2);
  EXPECT_EQ(Vabs(dir, {"bench", "collect", "--width", "4"}).rc, 2);
}

// The perception bench times the real training step per phase and runs the same net and loop
// in PyTorch (Debian's python3-torch, a test dependency) under both allocator settings.
TEST(Cli, BenchPerceptionBreaksTrainingIntoPhasesBesidePyTorch) {
  TempDir dir;
  for (const std::string kind : {"standard", "hybrid"}) {
    const Ran r = Vabs(dir, {"bench", "perception", "--kind", kind, "--threads", "1",
                             "--seconds", "0.3", "--width", "64", "--height", "32"},
                       std::chrono::seconds(100));
    ASSERT_EQ(r.rc, 0) << r.err;
    const auto j = nlohmann::json::parse(r.out);
    EXPECT_EQ(j["kind"], kind);
    EXPECT_GT(j["train_images_per_s"].get<double>(), 0);
    EXPECT_GT(j["python_train_images_per_s"].get<double>(), 0);
    EXPECT_GT(j["python_default_train_images_per_s"].get<double>(), 0);
    EXPECT_NEAR(j["ratio"].get<double>(),
                j["train_images_per_s"].get<double>() / j["python_train_images_per_s"].get<double>(),
                0.05 * j["ratio"].get<double>());
    // The phases account for the step: their sum is the total, and the total is the inverse
    // of the rate within the timer's slack.
    const auto& ph = j["train_ms_per_image"];
    double sum = 0;
    for (const char* p : {"augment", "assemble", "encode", "segment", "seg_loss", "backward",
                          "optimizer"}) {
      ASSERT_TRUE(ph.contains(p)) << p;
      EXPECT_GT(ph[p].get<double>(), 0) << p;
      sum += ph[p].get<double>();
    }
    ASSERT_EQ(ph.contains("detect"), kind == "hybrid");
    if (kind == "hybrid") {
      for (const char* p : {"targets", "detect", "det_loss"}) sum += ph[p].get<double>();
    }
    EXPECT_NEAR(sum, ph["total"].get<double>(), 0.02);
    EXPECT_NEAR(ph["total"].get<double>(), 1e3 / j["train_images_per_s"].get<double>(),
                0.25 * ph["total"].get<double>());
  }
  const Ran bad = Vabs(dir, {"bench", "perception", "--script", (dir / "missing.py")});
  EXPECT_EQ(bad.rc, 2);
  EXPECT_HAS(bad.err, "--no-python");
}

// The eval bench builds a Standard and a Hybrid policy with the real jobs, as a study does, and
// reports what perception costs inside the closed loop; a privileged policy has no perception.
TEST(Cli, BenchEvalMeasuresPerceptionInTheLoop) {
  TempDir dir;
  const std::vector<std::string> small = {"--episodes", "4", "--max-steps", "40", "--width",
                                          "64", "--height", "32", "--train-iterations", "5",
                                          "--perception-iterations", "5"};
  for (const std::string variant : {"std", "hybrid"}) {
    std::vector<std::string> args = {"bench", "eval", "--variant", variant};
    args.insert(args.end(), small.begin(), small.end());
    const Ran r = Vabs(dir, args, std::chrono::seconds(100));
    ASSERT_EQ(r.rc, 0) << r.err;
    EXPECT_HAS(r.err, variant + " policy at 64×32, its perception at 64×32");
    const auto j = nlohmann::json::parse(r.out);
    EXPECT_EQ(j["variant"], variant);
    EXPECT_EQ(j["outcomes_match"], true);
    EXPECT_EQ(j["perception_width"], 64);
    EXPECT_EQ(j["perception_height"], 32);
    EXPECT_EQ(j["width"], 64);
    for (const char* share :
         {"perception_share_of_step_single", "perception_share_of_step_batched"}) {
      ASSERT_TRUE(j.contains(share)) << share;
      EXPECT_GT(j[share].get<double>(), 0) << share;
      EXPECT_LE(j[share].get<double>(), 1) << share;
    }
    EXPECT_GT(j["perception_cpu_ms_per_image_batch1"].get<double>(), 0);
    EXPECT_GT(j["perception_cpu_ms_per_image_batched"].get<double>(), 0);
    const double gflop = j["perception_gflop_per_image"].get<double>();
    EXPECT_GT(gflop, 0);
    // GFLOP/s is the GFLOP of one image over its CPU time.
    EXPECT_NEAR(j["perception_gflops_per_s_batched"].get<double>(),
                gflop * 1e3 / j["perception_cpu_ms_per_image_batched"].get<double>(),
                0.01 * j["perception_gflops_per_s_batched"].get<double>());
    EXPECT_GT(j["batched_cpu_ms_per_step"].get<double>(), 0);  // existing fields stay
    EXPECT_GT(j["policy_cpu_ms_per_step_batched"].get<double>(), 0);
  }
  const Ran priv = Vabs(dir, {"bench", "eval", "--episodes", "2", "--max-steps", "20",
                              "--train-iterations", "5"});
  ASSERT_EQ(priv.rc, 0) << priv.err;
  const auto j = nlohmann::json::parse(priv.out);
  EXPECT_EQ(j["variant"], "priv");
  EXPECT_FALSE(j.contains("perception_share_of_step_batched"));
  const Ran bad = Vabs(dir, {"bench", "eval", "--variant", "foo"});
  EXPECT_EQ(bad.rc, 2);
  EXPECT_HAS(bad.err, "--variant: foo not in {priv,std,hybrid}");
}

TEST(Cli, WorkerRefusesADeviceItCannotUse) {
  TempDir dir;
  const Ran r = Vabs(dir, {"worker", "--connect", "tcp://127.0.0.1:1", "--device", "tpu"});
  EXPECT_EQ(r.rc, 2) << r.err;
  EXPECT_HAS(r.err, "--device tpu");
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

// ---- numeric options have ranges; no OpenCV exception escapes ----

TEST(Cli, NegativeAndOutOfRangeNumbersAreRefused) {
  TempDir dir;
  const std::vector<std::vector<std::string>> cases = {
      {"sim", "episode", "--seed", "-1"},
      {"sim", "episode", "--trace", "-5"},
      {"sim", "episode", "--route", "25"},
      {"sim", "nocrash", "--threads", "-2"},
      {"sim", "map", "--out", dir / "m.png", "--steps", "-10"},
      {"sim", "map", "--out", dir / "m.png", "--px-per-m", "-2"},
      {"sim", "map", "--out", dir / "m.png", "--px-per-m", "0"},
      {"sim", "video", "--out", dir / "v.avi", "--max-steps", "-1"},
      {"sim", "render", "--out", dir / "f.png", "--weather", "15"},
      {"sim", "routes", "--seed", "-3"},
      {"local", "x.textproto", "--workers", "0"},
      {"coordinator", "--noop-jobs", "-4"},
      {"dashboard", "x.db", "--poll-ms", "-1"},
  };
  for (const auto& args : cases) {
    const Ran r = Vabs(dir, args);
    std::string line;
    for (const auto& a : args) line += a + " ";
    EXPECT_EQ(r.rc, 2) << line << "\n" << r.err;
    // CLI11 names the option and its range; never an OpenCV assertion or an abort.
    EXPECT_LACKS(r.err, "OpenCV");
    EXPECT_TRUE(Has(r.err, args[args.size() - 2] + ": ")) << line << "\n" << r.err;
    EXPECT_TRUE(Has(r.err, "not in range") || Has(r.err, "must be a whole number >= 0"))
        << line << "\n"
        << r.err;
  }
  EXPECT_FALSE(std::filesystem::exists(dir / "v.avi"));
}

TEST(Cli, SimImageCommandsNeedOutAndNameTheirFormat) {
  TempDir dir;
  for (const char* command : {"render", "map", "video"}) {
    const Ran r = Vabs(dir, {"sim", command});
    EXPECT_EQ(r.rc, 2) << command;
    EXPECT_HAS(r.err, "--out is required");
  }
  const Ran mp4 = Vabs(dir, {"sim", "video", "--out", dir / "v.mp4"});
  EXPECT_EQ(mp4.rc, 2);
  EXPECT_HAS(mp4.err, "MJPEG in an AVI container");
  EXPECT_HAS(mp4.err, ".avi");
  // An extension OpenCV has no writer for throws inside imwrite: caught at the command.
  const Ran xyz = Vabs(dir, {"sim", "render", "--out", dir / "f.xyz"});
  EXPECT_EQ(xyz.rc, 1);
  EXPECT_HAS(xyz.err, "vabs sim render");
}

TEST(Cli, MapHasALegendPanel) {
  TempDir dir;
  const Ran r =
      Vabs(dir, {"sim", "map", "--town", "Town01", "--out", dir / "m.png", "--steps", "0"});
  ASSERT_EQ(r.rc, 0) << r.err;
  const cv::Mat img = cv::imread(dir / "m.png");
  ASSERT_FALSE(img.empty());
  // The panel: 210 px of dark background on the right, with light text in it.
  const cv::Mat panel = img(cv::Rect(img.cols - 210, 0, 210, img.rows));
  int background = 0, text = 0;
  for (int y = 0; y < panel.rows; ++y) {
    for (int x = 0; x < panel.cols; ++x) {
      const cv::Vec3b p = panel.at<cv::Vec3b>(y, x);
      background += p == cv::Vec3b(30, 30, 30);
      text += p[0] > 200 && p[1] > 200 && p[2] > 200;
    }
  }
  EXPECT_GT(background, panel.rows * panel.cols / 2);
  EXPECT_GT(text, 500);
}

// ---- replays and videos ----

std::vector<std::string> Split(const std::string& line) {
  std::istringstream in(line);
  std::vector<std::string> words;
  for (std::string w; in >> w;) words.push_back(w);
  return words;
}

TEST(Cli, NoCrashEpisodeLinesReplayWithSimEpisode) {
  TempDir dir;
  const Ran nocrash = Vabs(dir, {"sim", "nocrash", "--town", "Town02", "--densities", "dense",
                                 "--episodes", "--json", "--threads", "2"});
  ASSERT_EQ(nocrash.rc, 0) << nocrash.err;
  std::vector<nlohmann::json> episodes;
  std::istringstream lines(nocrash.out);
  for (std::string line; std::getline(lines, line);) {
    auto j = nlohmann::json::parse(line);
    if (j.contains("replay")) episodes.push_back(j);
  }
  ASSERT_EQ(episodes.size(), 25u);
  // Replay a success and, if there is one, an episode that is not: same outcome, steps, hash.
  std::vector<nlohmann::json> picked = {episodes[0]};
  for (const auto& e : episodes) {
    if (e["outcome"] != episodes[0]["outcome"]) {
      picked.push_back(e);
      break;
    }
  }
  for (const auto& e : picked) {
    auto words = Split(e["replay"].get<std::string>());
    ASSERT_GE(words.size(), 3u);
    ASSERT_EQ(words[0], "vabs");
    words.erase(words.begin());
    const Ran replay = Vabs(dir, words);
    ASSERT_EQ(replay.rc, 0) << replay.err;
    const auto r = nlohmann::json::parse(replay.out);
    EXPECT_EQ(r["outcome"], e["outcome"]) << e["replay"];
    EXPECT_EQ(r["steps"], e["steps"]) << e["replay"];
    EXPECT_EQ(r["state_hash"], e["state_hash"]) << e["replay"];
    EXPECT_EQ(r["seed"], e["seed"]) << e["replay"];
  }
}

// Counts libjpeg's warnings (e.g. "premature end of data segment") instead of printing them.
struct JpegCheck {
  jpeg_error_mgr err;
  int warnings = 0;
  std::string first;
};

void CountWarning(j_common_ptr cinfo, int level) {
  if (level >= 0) return;  // trace messages
  auto* check = reinterpret_cast<JpegCheck*>(cinfo->err);
  if (check->warnings++ == 0) {
    char text[JMSG_LENGTH_MAX];
    (*cinfo->err->format_message)(cinfo, text);
    check->first = text;
  }
}

// Decodes one JPEG fully; returns the number of warnings and the first one.
int DecodeJpeg(const std::string& bytes, int* width, int* height, std::string* first) {
  JpegCheck check;
  jpeg_decompress_struct cinfo;
  cinfo.err = jpeg_std_error(&check.err);
  check.err.emit_message = CountWarning;
  jpeg_create_decompress(&cinfo);
  jpeg_mem_src(&cinfo, reinterpret_cast<const unsigned char*>(bytes.data()), bytes.size());
  jpeg_read_header(&cinfo, TRUE);
  jpeg_start_decompress(&cinfo);
  std::vector<unsigned char> row(cinfo.output_width * cinfo.output_components);
  while (cinfo.output_scanline < cinfo.output_height) {
    unsigned char* p = row.data();
    jpeg_read_scanlines(&cinfo, &p, 1);
  }
  *width = static_cast<int>(cinfo.output_width);
  *height = static_cast<int>(cinfo.output_height);
  jpeg_finish_decompress(&cinfo);
  jpeg_destroy_decompress(&cinfo);
  *first = check.first;
  return check.warnings;
}

uint32_t Le32(const std::string& b, size_t at) {
  return static_cast<uint32_t>(static_cast<unsigned char>(b[at])) |
         static_cast<uint32_t>(static_cast<unsigned char>(b[at + 1])) << 8 |
         static_cast<uint32_t>(static_cast<unsigned char>(b[at + 2])) << 16 |
         static_cast<uint32_t>(static_cast<unsigned char>(b[at + 3])) << 24;
}

// The frames of an MJPEG AVI: the 00dc chunks of its movi list, walked from the RIFF header.
std::vector<std::string> AviFrames(const std::string& avi, uint32_t* header_frames) {
  std::vector<std::string> frames;
  if (avi.size() < 12 || avi.compare(0, 4, "RIFF") != 0 || avi.compare(8, 4, "AVI ") != 0)
    return frames;
  *header_frames = 0;
  std::function<void(size_t, size_t)> walk = [&](size_t at, size_t end) {
    while (at + 8 <= end) {
      const std::string id = avi.substr(at, 4);
      const uint32_t size = Le32(avi, at + 4);
      if (at + 8 + size > avi.size()) return;
      if (id == "LIST") {
        walk(at + 12, at + 8 + size);
      } else if (id == "avih") {
        *header_frames = Le32(avi, at + 8 + 16);
      } else if (id == "00dc") {
        frames.push_back(avi.substr(at + 8, size));
      }
      at += 8 + size + (size & 1);
    }
  };
  walk(12, avi.size());
  return frames;
}

TEST(Cli, VideoFramesAllDecodeWithoutJpegWarnings) {
  TempDir dir;
  // 150 frames: OpenCV 4.6's MJPEG writer cut about one frame in 32 short; this would see ~5.
  const Ran r = Vabs(dir, {"sim", "video", "--town", "Town01", "--density", "dense", "--route", "3",
                           "--max-steps", "150", "--scale", "2", "--out", dir / "v.avi", "--json"});
  ASSERT_EQ(r.rc, 0) << r.err;
  EXPECT_EQ(nlohmann::json::parse(r.out)["frames"], 150);
  uint32_t header_frames = 0;
  const auto frames = AviFrames(Slurp(dir / "v.avi"), &header_frames);
  ASSERT_EQ(frames.size(), 150u);
  EXPECT_EQ(header_frames, 150u);
  for (size_t i = 0; i < frames.size(); ++i) {
    int w = 0, h = 0;
    std::string first;
    EXPECT_EQ(DecodeJpeg(frames[i], &w, &h, &first), 0) << "frame " << i << ": " << first;
    EXPECT_EQ(w, 2 * 200 * 2);
  }
  // A player reads the container: OpenCV's AVI reader finds every frame.
  cv::VideoCapture capture(dir / "v.avi");
  ASSERT_TRUE(capture.isOpened());
  int read = 0;
  for (cv::Mat frame; capture.read(frame);) {
    EXPECT_EQ(frame.cols, 800);
    ++read;
  }
  EXPECT_EQ(read, 150);
}

}  // namespace
}  // namespace vabs::testing
