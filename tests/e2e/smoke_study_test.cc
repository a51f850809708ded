// The smallest real study (studies/smoke.textproto) end to end through `vabs local`: every
// real job kind runs, Table II has numbers in every planned cell, and a second run on the
// same store reuses every finished key.
#include <gtest/gtest.h>
#include <sqlite3.h>

#include <fstream>
#include <string>
#include <vector>

#include "tests/e2e/process.h"

namespace vabs::testing {
namespace {

// One integer from a query on a study file.
int64_t QueryInt(const std::string& db, const std::string& sql) {
  sqlite3* h = nullptr;
  EXPECT_EQ(sqlite3_open_v2(db.c_str(), &h, SQLITE_OPEN_READONLY, nullptr), SQLITE_OK);
  sqlite3_stmt* st = nullptr;
  EXPECT_EQ(sqlite3_prepare_v2(h, sql.c_str(), -1, &st, nullptr), SQLITE_OK)
      << sql << ": " << sqlite3_errmsg(h);
  int64_t v = -1;
  if (st != nullptr && sqlite3_step(st) == SQLITE_ROW) v = sqlite3_column_int64(st, 0);
  sqlite3_finalize(st);
  sqlite3_close(h);
  return v;
}

// One text value from a query on a study file.
std::string QueryText(const std::string& db, const std::string& sql) {
  sqlite3* h = nullptr;
  EXPECT_EQ(sqlite3_open_v2(db.c_str(), &h, SQLITE_OPEN_READONLY, nullptr), SQLITE_OK);
  sqlite3_stmt* st = nullptr;
  EXPECT_EQ(sqlite3_prepare_v2(h, sql.c_str(), -1, &st, nullptr), SQLITE_OK) << sql;
  std::string v;
  if (st != nullptr && sqlite3_step(st) == SQLITE_ROW) {
    v = reinterpret_cast<const char*>(sqlite3_column_text(st, 0));
  }
  sqlite3_finalize(st);
  sqlite3_close(h);
  return v;
}

// The lines of a text file.
std::vector<std::string> Lines(const std::string& path) {
  std::ifstream in(path);
  std::vector<std::string> lines;
  for (std::string line; std::getline(in, line);) lines.push_back(line);
  return lines;
}

TEST(SmokeStudy, EveryRealKindRunsFillsTableIIIAndReusesItsKeys) {
  TempDir dir;
  const std::string spec = std::string(VABS_SOURCE_DIR) + "/studies/smoke.textproto";
  const std::string store = dir / "store", db = dir / "smoke.db";
  Process first(
      {"local", spec, "--workers", "2", "--db", db, "--store", store, "--no-progress", "--json"},
      dir / "first.out");
  ASSERT_EQ(first.Wait(std::chrono::minutes(8)), 0) << first.err() << first.out();

  // 1 + 1 collect, 2 perception, 2 abstract, 4 policies, 4 evaluations.
  EXPECT_EQ(QueryInt(db, "SELECT count(*) FROM jobs WHERE state = 'done'"), 14);
  for (const char* kind : {"collect_control", "collect_perception", "train_perception", "abstract",
                           "train_policy", "evaluate"}) {
    EXPECT_GT(QueryInt(db, std::string("SELECT count(*) FROM jobs WHERE state = 'done' AND "
                                       "stage = '") +
                               kind + "'"),
              0)
        << kind;
  }
  // Every planned Table II cell has all its seeds and a mean.
  // 2 variants × (empty + the overall "O" row).
  EXPECT_EQ(QueryInt(db, "SELECT count(*) FROM seed_stats WHERE density != 'overall'"), 2);
  EXPECT_EQ(QueryInt(db, "SELECT count(*) FROM seed_stats"), 4);
  EXPECT_EQ(QueryInt(db,
                     "SELECT count(*) FROM seed_stats WHERE mean IS NULL OR "
                     "seeds != planned_seeds"),
            0);
  EXPECT_EQ(QueryInt(db, "SELECT count(*) FROM episodes"), 2 * 2 * 2);  // variants × seeds × routes
  EXPECT_GT(QueryInt(db, "SELECT count(*) FROM training_curves"), 0);
  EXPECT_GT(QueryInt(db, "SELECT count(*) FROM perception_metrics"), 0);

  // A trained policy driven with `vabs drive --trace`: a video, and a CSV row per step with
  // the expert's decision beside the policy's.
  const std::string policy =
      QueryText(db, "SELECT key FROM jobs WHERE stage = 'train_policy' AND state = 'done' LIMIT 1");
  ASSERT_FALSE(policy.empty());
  Process drive({"drive", store + "/" + policy, "--density", "empty", "--route", "0", "--weather",
                 "10", "--out", dir / "ep.avi", "--trace", dir / "ep.csv"},
                dir / "drive.out");
  ASSERT_EQ(drive.Wait(std::chrono::minutes(3)), 0) << drive.err();
  const std::string summary = drive.out();
  const auto at = summary.find("\"steps\":");
  ASSERT_NE(at, std::string::npos) << summary;
  const int steps = std::stoi(summary.substr(at + 8));
  const auto trace = Lines(dir / "ep.csv");
  ASSERT_EQ(static_cast<int>(trace.size()), steps + 1) << summary;  // the header and a row a step
  EXPECT_EQ(trace[0].rfind("step,x_m,y_m,speed_mps,command,steer,throttle,brake,", 0), 0u);
  EXPECT_NE(trace[0].find("expert_target_speed_mps,expert_reason,lead_gap_m"), std::string::npos);
  int reasons = 0;  // each row names what the expert reacts to
  for (size_t i = 1; i < trace.size(); ++i) {
    for (const char* r : {",cruise,", ",turn,", ",light,", ",vehicle,", ",pedestrian,", ",goal,"}) {
      reasons += trace[i].find(r) != std::string::npos;
    }
  }
  EXPECT_EQ(reasons, steps);

  // `vabs drive --episode-seed` replays one of the study's own episodes, state for state.
  const std::string where =
      "FROM episodes e JOIN jobs j ON j.key = '" + policy +
      "' WHERE e.variant = j.variant AND e.training_seed = j.training_seed ORDER BY e.id LIMIT 1";
  const std::string route = QueryText(db, "SELECT e.route " + where);
  ASSERT_FALSE(route.empty());
  Process replay({"drive", store + "/" + policy, "--town", QueryText(db, "SELECT e.town " + where),
                  "--density", QueryText(db, "SELECT e.density " + where), "--route", route,
                  "--weather", QueryText(db, "SELECT e.weather " + where), "--episode-seed",
                  QueryText(db, "SELECT e.seed " + where), "--out", dir / "replay.avi"},
                 dir / "replay.out");
  ASSERT_EQ(replay.Wait(std::chrono::minutes(3)), 0) << replay.err();
  EXPECT_NE(
      replay.out().find("\"state_hash\":\"" + QueryText(db, "SELECT e.state_hash " + where) + "\""),
      std::string::npos)
      << replay.out();
  Process bad({"drive", store + "/" + policy, "--episode-seed", "12x", "--out", dir / "bad.avi"},
              dir / "bad.out");
  EXPECT_EQ(bad.Wait(std::chrono::minutes(1)), 2);
  EXPECT_NE(bad.err().find("--episode-seed 12x"), std::string::npos) << bad.err();

  // The same study on the same store: every key is imported, nothing runs.
  Process second({"local", spec, "--workers", "2", "--db", dir / "again.db", "--store", store,
                  "--no-progress", "--json"},
                 dir / "second.out");
  ASSERT_EQ(second.Wait(std::chrono::minutes(2)), 0) << second.err();
  EXPECT_NE(second.out().find("\"imported\":14"), std::string::npos) << second.out();
  EXPECT_NE(second.out().find("\"jobs_run\":0"), std::string::npos) << second.out();
}

}  // namespace
}  // namespace vabs::testing
