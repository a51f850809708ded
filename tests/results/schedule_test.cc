// Makespan against its lower bound on a hand-built study file whose figures are known.
#include "results/schedule.h"

#include <gtest/gtest.h>

#include "results/report.h"

namespace vabs::results {
namespace {

// collect (10 s) -> train (20 s) -> evaluate (5 s), plus an independent evaluate (5 s) and a
// job imported from the artifact store (wall_s 100, which this study did not spend).
// Two one-thread workers; a third replaced the second one after it died (no extra capacity).
// Makespan 00:00:00 -> 00:00:40. Job time 40 s / 2 threads = 20 s; critical path 35 s.
void WriteStudy(Db& db, bool finished) {
  ASSERT_TRUE(db.Exec(std::string("INSERT INTO studies(id, name, seed, spec_text, spec_sha256, "
                                  "created_at, finished_at) VALUES (1, 's', 1, '', '', "
                                  "'2026-01-01T00:00:00Z', ") +
                      (finished ? "'2026-01-01T00:00:41Z'" : "NULL") + ")")
                  .ok());
  const struct {
    const char* key;
    const char* stage;
    const char* worker;
    const char* start;
    const char* finish;
    double wall_s;
  } kJobs[] = {
      {"a", "collect_control", "w1", "00:00:00.000", "00:00:10.500", 10},
      {"b", "train_policy", "w1", "00:00:11", "00:00:31", 20},
      {"c", "evaluate", "w2", "00:00:33", "00:00:40", 5},
      {"d", "evaluate", "w2", "00:00:01", "00:00:06", 5},
      {"e", "abstract", "artifact-store", "00:00:00", "00:00:00", 100},
  };
  for (const auto& j : kJobs) {
    auto st = db.Prepare(
        "INSERT INTO jobs(key, kind, kind_version, seed, spec, state, created_at, started_at, "
        "finished_at, wall_s, stage, worker) VALUES (?1, 'noop', 1, 0, x'', 'done', "
        "'2026-01-01T00:00:00Z', ?2, ?3, ?4, ?5, ?6)");
    ASSERT_TRUE(st.ok());
    st->Bind(1, j.key)
        .Bind(2, std::string("2026-01-01T") + j.start + "Z")
        .Bind(3, std::string("2026-01-01T") + j.finish + "Z")
        .Bind(4, j.wall_s)
        .Bind(5, j.stage)
        .Bind(6, j.worker);
    ASSERT_TRUE(st->Run().ok());
    ASSERT_TRUE(
        db.Exec(std::string("INSERT INTO study_jobs VALUES (1, '") + j.key + "')").ok());
  }
  ASSERT_TRUE(db.Exec("INSERT INTO job_inputs VALUES ('b', 'a'), ('c', 'b'), ('c', 'e')").ok());
  ASSERT_TRUE(db.Exec("INSERT INTO workers(id, threads, first_seen, last_seen, state) VALUES "
                      "('w1', 1, '2026-01-01T00:00:00Z', '2026-01-01T00:00:41Z', 'gone'), "
                      "('w2', 1, '2026-01-01T00:00:00Z', '2026-01-01T00:00:20Z', 'lost'), "
                      "('w3', 1, '2026-01-01T00:00:20Z', '2026-01-01T00:00:41Z', 'gone'), "
                      "('old', 8, '2025-01-01T00:00:00Z', '2025-01-01T01:00:00Z', 'gone')")
                  .ok());
}

TEST(Schedule, MakespanAgainstItsLowerBound) {
  auto db = Db::Open(":memory:");
  ASSERT_TRUE(db.ok());
  WriteStudy(**db, true);
  auto summaries = ReadScheduleSummaries(**db);
  ASSERT_TRUE(summaries.ok()) << summaries.status().ToString();
  ASSERT_EQ(summaries->size(), 1u);
  const ScheduleSummary& s = (*summaries)[0];
  EXPECT_EQ(s.jobs_run, 4);
  EXPECT_DOUBLE_EQ(s.makespan_s, 40.0);
  EXPECT_DOUBLE_EQ(s.job_seconds, 40.0);
  EXPECT_EQ(s.worker_threads, 2);
  EXPECT_DOUBLE_EQ(s.work_bound_s, 20.0);
  EXPECT_DOUBLE_EQ(s.critical_path_s, 35.0);
  EXPECT_EQ(s.critical_path,
            (std::vector<std::string>{"collect_control", "train_policy", "evaluate"}));
  EXPECT_DOUBLE_EQ(s.lower_bound_s, 35.0);
  EXPECT_NEAR(s.ratio, 40.0 / 35.0, 1e-12);
  const auto j = ScheduleJson(s);
  EXPECT_NEAR(j["ratio"].get<double>(), 1.142857, 1e-6);

  // And in the report, as its own table.
  auto report = BuildReport(**db);
  ASSERT_TRUE(report.ok()) << report.status().ToString();
  const std::string md = RenderMarkdown(*report);
  EXPECT_NE(md.find("| s     |        4 |         40.0 |         40.0 |              2 |"),
            std::string::npos)
      << md;
  EXPECT_NE(md.find("1.143"), std::string::npos);
  EXPECT_NE(md.find("collect_control > train_policy > evaluate"), std::string::npos);
}

TEST(Schedule, AStudyInProgressHasNone) {
  auto db = Db::Open(":memory:");
  ASSERT_TRUE(db.ok());
  WriteStudy(**db, false);
  auto summaries = ReadScheduleSummaries(**db);
  ASSERT_TRUE(summaries.ok());
  EXPECT_TRUE(summaries->empty());
  auto report = BuildReport(**db);
  ASSERT_TRUE(report.ok());
  for (const auto& t : report->tables) EXPECT_NE(t.id, "schedule");
}

TEST(Schedule, MalformedTimesAreCorruption) {
  auto db = Db::Open(":memory:");
  ASSERT_TRUE(db.ok());
  WriteStudy(**db, true);
  ASSERT_TRUE((*db)->Exec("UPDATE jobs SET finished_at = 'yesterday' WHERE key = 'b'").ok());
  auto summaries = ReadScheduleSummaries(**db);
  ASSERT_FALSE(summaries.ok());
  EXPECT_EQ(summaries.status().code(), StatusCode::kCorruption);
  EXPECT_NE(summaries.status().message().find("yesterday"), std::string::npos);
}

TEST(Schedule, ParseIsoSeconds) {
  EXPECT_DOUBLE_EQ(*ParseIsoSeconds("1970-01-01T00:01:00Z"), 60.0);
  EXPECT_NEAR(*ParseIsoSeconds("1970-01-01T00:00:01.250Z"), 1.25, 1e-12);
  EXPECT_FALSE(ParseIsoSeconds("1970-01-01 00:00:01").has_value());
  EXPECT_FALSE(ParseIsoSeconds("1970-01-01T00:00:01.5").has_value());  // no Z
  EXPECT_FALSE(ParseIsoSeconds("").has_value());
}

}  // namespace
}  // namespace vabs::results
