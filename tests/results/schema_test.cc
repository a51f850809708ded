// Schema migrations of the study file: an old file is upgraded, a newer one refused, and the
// statistics views answer in the plain sqlite3 shell.
#include "results/schema.h"

#include <gtest/gtest.h>
#include <sqlite3.h>

#include <cstdio>
#include <filesystem>

#include "results/db.h"
#include "results/report.h"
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

// DESIGN §6: anyone can query the file with the sqlite3 shell. The views use only built-in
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
