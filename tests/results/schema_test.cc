// Schema migrations of the study file: an old file is upgraded, a newer one refused, and the
// statistics views answer in the plain sqlite3 shell.
#include "results/schema.h"

#include <gtest/gtest.h>
#include <sqlite3.h>

#include <cstdio>
#include <filesystem>

#include "results/db.h"
#include "results/progress.h"
#include "results/report.h"
#include "results/statistics.h"
#include "results/views.h"
#include "study_fixture.h"

namespace vabs::results {
namespace {

// A file as a vabs of schema version 1 left it.
void WriteVersion1File(const std::string& path) {
  sqlite3* raw = nullptr;
  ASSERT_EQ(sqlite3_open(path.c_str(), &raw), SQLITE_OK);
  ASSERT_EQ(sqlite3_exec(raw, Migrations()[0].c_str(), nullptr, nullptr, nullptr), SQLITE_OK);
  ASSERT_EQ(sqlite3_exec(raw, "INSERT INTO schema_version VALUES (1, '2026-01-01T00:00:00Z')",
                         nullptr, nullptr, nullptr),
            SQLITE_OK);
  sqlite3_close(raw);
}

TEST(Schema, UpgradesAVersion1File) {
  const std::string path = testing::MakeTempDir() + "/v1.db";
  WriteVersion1File(path);
  // A reader refuses it and says how to upgrade.
  auto reader = OpenStudyForReading(path);
  ASSERT_FALSE(reader.ok());
  EXPECT_EQ(reader.status().code(), StatusCode::kFailedPrecondition);
  EXPECT_NE(reader.status().message().find("older than this vabs"), std::string::npos);
  EXPECT_NE(reader.status().message().find("vabs report --upgrade"), std::string::npos);
  // A writer migrates it.
  {
    auto db = Db::Open(path);
    ASSERT_TRUE(db.ok()) << db.status().ToString();
    EXPECT_EQ(*SchemaVersion(**db), kSchemaVersion);
    ASSERT_TRUE(testing::WriteFixtureStudy(**db).ok());
  }
  auto upgraded = OpenStudyForReading(path);
  ASSERT_TRUE(upgraded.ok()) << upgraded.status().ToString();
  EXPECT_EQ(*(*upgraded)->QueryInt("SELECT count(*) FROM seed_stats WHERE variant = 'cilrs'"), 4);
}

// A file as a vabs of schema version 5 left it (before job_progress), with one study whose
// first job runs and second is done.
void WriteVersion5File(const std::string& path) {
  sqlite3* raw = nullptr;
  ASSERT_EQ(sqlite3_open(path.c_str(), &raw), SQLITE_OK);
  for (int v = 1; v <= 5; ++v) {
    ASSERT_EQ(sqlite3_exec(raw, Migrations()[v - 1].c_str(), nullptr, nullptr, nullptr), SQLITE_OK)
        << "migration " << v;
    const std::string row =
        "INSERT INTO schema_version VALUES (" + std::to_string(v) + ", '2026-01-01T00:00:00Z')";
    ASSERT_EQ(sqlite3_exec(raw, row.c_str(), nullptr, nullptr, nullptr), SQLITE_OK);
  }
  const char* rows = R"sql(
INSERT INTO studies(id, name, seed, spec_text, spec_sha256, created_at)
  VALUES (1, 'old', 1, '', '', '2026-01-01T00:00:00Z');
INSERT INTO jobs(id, key, kind, kind_version, seed, spec, state, attempts, worker, created_at,
                 stage, variant, training_seed)
  VALUES (1, 'k1', 'train_policy', 1, 1, x'', 'running', 1, 'w1', '2026-01-01T00:00:00Z',
          'train_policy', 'priv6', 1),
         (2, 'k2', 'train_policy', 1, 2, x'', 'done', 1, 'w1', '2026-01-01T00:00:00Z',
          'train_policy', 'priv6', 2);
INSERT INTO study_jobs VALUES (1, 'k1'), (1, 'k2');
)sql";
  ASSERT_EQ(sqlite3_exec(raw, rows, nullptr, nullptr, nullptr), SQLITE_OK);
  sqlite3_close(raw);
}

TEST(Schema, UpgradesAVersion5FileToJobProgress) {
  const std::string path = testing::MakeTempDir() + "/v5.db";
  WriteVersion5File(path);
  // `vabs status` on the old file (read-only, no upgrade): the running job, no progress.
  {
    OpenOptions ro;
    ro.read_only = true;
    auto db = Db::Open(path, ro);
    ASSERT_TRUE(db.ok()) << db.status().ToString();
    EXPECT_EQ(*SchemaVersion(**db), 5);
    auto running = ReadRunningJobs(**db);
    ASSERT_TRUE(running.ok()) << running.status().ToString();
    ASSERT_EQ(running->size(), 1u) << running->dump();
    EXPECT_EQ((*running)[0]["key"], "k1");
    EXPECT_EQ((*running)[0]["variant"], "priv6");
    EXPECT_EQ((*running)[0]["training_seed"], 1);
    EXPECT_TRUE((*running)[0]["step"].is_null());
    // A file from before v7 does not say whether a leased job started: it reads as started.
    EXPECT_EQ((*running)[0]["started"], true);
  }
  // A writer migrates it: job_progress appears, the old rows stay.
  {
    auto db = Db::Open(path);
    ASSERT_TRUE(db.ok()) << db.status().ToString();
    EXPECT_EQ(*SchemaVersion(**db), kSchemaVersion);
    EXPECT_EQ(*(*db)->QueryInt("SELECT count(*) FROM job_progress"), 0);
    EXPECT_EQ(*(*db)->QueryInt("SELECT count(*) FROM jobs"), 2);
    ASSERT_TRUE((*db)
                    ->Exec("INSERT INTO job_progress VALUES (1, 'k1', 1, 'w1', 240, 400, 0.091,"
                           " 372.0, 41.0, strftime('%Y-%m-%dT%H:%M:%fZ', 'now'));"
                           // an earlier attempt's row is not the running attempt's progress
                           "INSERT INTO job_progress VALUES (2, 'k2', 0, 'w0', 5, 400, 1.0,"
                           " 300.0, 90.0, '2026-01-01T00:00:00Z')")
                    .ok());
  }
  auto reader = OpenStudyForReading(path);
  ASSERT_TRUE(reader.ok()) << reader.status().ToString();
  auto running = ReadRunningJobs(**reader);
  ASSERT_TRUE(running.ok()) << running.status().ToString();
  ASSERT_EQ(running->size(), 1u);
  const auto& r = (*running)[0];
  EXPECT_EQ(r["step"], 240);
  EXPECT_EQ(r["total_steps"], 400);
  EXPECT_DOUBLE_EQ(r["loss"].get<double>(), 0.091);
  EXPECT_DOUBLE_EQ(r["samples_per_s"].get<double>(), 372.0);
  EXPECT_DOUBLE_EQ(r["eta_s"].get<double>(), 41.0);
  EXPECT_GE(r["age_s"].get<double>(), 0.0);
  EXPECT_LT(r["age_s"].get<double>(), 60.0);
  EXPECT_EQ(r["started"], true) << "it reported progress";
  // A new attempt that has not reported yet shows no progress, not the old attempt's.
  {
    auto db = Db::Open(path);
    ASSERT_TRUE(db.ok());
    ASSERT_TRUE((*db)->Exec("UPDATE jobs SET attempts = 2 WHERE id = 1").ok());
  }
  auto again = ReadRunningJobs(**reader);
  ASSERT_TRUE(again.ok());
  ASSERT_EQ(again->size(), 1u);
  EXPECT_TRUE((*again)[0]["step"].is_null()) << again->dump();
  EXPECT_EQ((*again)[0]["started"], false) << "v7 knows it has not started";
}

int64_t SchemaCookie(Db& db) { return *db.QueryInt("PRAGMA schema_version"); }

TEST(Schema, ViewsAndTheTTableAreKeptUpToDateAndWrittenOnlyWhenTheyDiffer) {
  const std::string path = testing::MakeTempDir() + "/views.db";
  int64_t cookie = 0;
  {
    auto db = Db::Open(path);
    ASSERT_TRUE(db.ok()) << db.status().ToString();
    ASSERT_TRUE(testing::WriteFixtureStudy(**db).ok());
    cookie = SchemaCookie(**db);
    EXPECT_EQ(*(*db)->QueryInt("SELECT count(*) FROM sqlite_master WHERE type = 'view'"),
              static_cast<int64_t>(Views().size()));
    EXPECT_EQ(*(*db)->QueryInt("SELECT count(*) FROM t_quantiles"),
              static_cast<int64_t>(StudentT975Table().size()));
  }
  {
    // An up-to-date file: opening it rewrites nothing.
    auto db = Db::Open(path);
    ASSERT_TRUE(db.ok()) << db.status().ToString();
    EXPECT_EQ(SchemaCookie(**db), cookie);
    // A file whose views and t rows an other build left: a stale view, a changed one, a
    // missing one, a wrong t row.
    ASSERT_TRUE((*db)->Exec("DROP VIEW seed_stats; CREATE VIEW seed_stats AS SELECT 1 AS x;"
                            " DROP VIEW repetition_stats; CREATE VIEW old_view AS SELECT 2;"
                            " UPDATE t_quantiles SET t975 = 9 WHERE df = 4;")
                    .ok());
  }
  auto db = Db::Open(path);
  ASSERT_TRUE(db.ok()) << db.status().ToString();
  EXPECT_EQ(*(*db)->QueryInt("SELECT count(*) FROM sqlite_master WHERE name = 'old_view'"), 0);
  for (const View& v : Views()) {
    auto q = (*db)->Prepare("SELECT sql FROM sqlite_master WHERE type = 'view' AND name = ?1");
    ASSERT_TRUE(q.ok());
    q->Bind(1, v.name);
    ASSERT_TRUE(*q->Step()) << v.name;
    EXPECT_EQ(q->ColumnText(0), v.sql);
  }
  auto t4 = (*db)->Prepare("SELECT t975 FROM t_quantiles WHERE df = 4");
  ASSERT_TRUE(t4.ok() && *t4->Step());
  EXPECT_DOUBLE_EQ(t4->ColumnDouble(0), StudentT975(4));
  EXPECT_EQ(*(*db)->QueryInt("SELECT count(*) FROM seed_stats WHERE variant = 'cilrs'"), 4);
}

TEST(Schema, RefusesANewerFile) {
  const std::string path = testing::MakeTempDir() + "/new.db";
  { ASSERT_TRUE(Db::Open(path).ok()); }
  {
    auto db = Db::Open(path);
    ASSERT_TRUE(db.ok());
    ASSERT_TRUE((*db)->Exec("INSERT INTO schema_version VALUES (99, 'later')").ok());
  }
  auto reader = OpenStudyForReading(path);
  ASSERT_FALSE(reader.ok());
  EXPECT_EQ(reader.status().code(), StatusCode::kFailedPrecondition);
  EXPECT_NE(reader.status().message().find("99"), std::string::npos);
  auto writer = Db::Open(path);
  ASSERT_FALSE(writer.ok());
  EXPECT_NE(writer.status().message().find("newer"), std::string::npos);
}

TEST(Schema, RefusesAFileThatIsNotAStudy) {
  const std::string path = testing::MakeTempDir() + "/other.db";
  sqlite3* raw = nullptr;
  ASSERT_EQ(sqlite3_open(path.c_str(), &raw), SQLITE_OK);
  ASSERT_EQ(sqlite3_exec(raw, "CREATE TABLE t(x)", nullptr, nullptr, nullptr), SQLITE_OK);
  sqlite3_close(raw);
  auto reader = OpenStudyForReading(path);
  ASSERT_FALSE(reader.ok());
  EXPECT_NE(reader.status().message().find("not a vabs study file"), std::string::npos);
  EXPECT_FALSE(OpenStudyForReading(testing::MakeTempDir() + "/missing.db").ok());
}

// docs/design.md: anyone can query the file with the sqlite3 shell. The views use only built-in
// SQL (and sqrt), so the shell gives the paper's CILRS Empty figures.
TEST(Schema, ViewsWorkInTheSqlite3Shell) {
  if (std::system("command -v sqlite3 >/dev/null 2>&1") != 0) {
    GTEST_SKIP() << "no sqlite3 shell (apt-get install sqlite3)";
  }
  const std::string dir = testing::MakeTempDir();
  const std::string path = dir + "/study.db";
  ASSERT_TRUE(testing::CreateFixtureStudy(path).ok());
  const std::string out = dir + "/out.txt";
  const std::string cmd = "sqlite3 " + path +
                          " \"SELECT printf('%.2f %.2f %.2f %d/%d', mean, std, cv, seeds, "
                          "planned_seeds) FROM seed_stats WHERE variant = 'cilrs' AND density = "
                          "'empty'; SELECT printf('%d/%d %d', seeds, planned_seeds, failed_seeds)"
                          " FROM seed_stats WHERE variant = 'std6' AND density = 'overall';\" > " +
                          out;
  ASSERT_EQ(std::system(cmd.c_str()), 0);
  FILE* f = std::fopen(out.c_str(), "r");
  ASSERT_NE(f, nullptr);
  char buf[256] = {};
  const size_t n = std::fread(buf, 1, sizeof buf - 1, f);
  std::fclose(f);
  EXPECT_EQ(std::string(buf, n), "41.20 8.79 0.21 5/5\n2/3 1\n");
}

}  // namespace
}  // namespace vabs::results
