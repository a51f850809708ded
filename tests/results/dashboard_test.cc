// The dashboard server over a real loopback socket (ephemeral port): page, status, tables.
#include "results/dashboard.h"

#include <gtest/gtest.h>
#include <httplib.h>

#include "study_fixture.h"

namespace vabs::results {
namespace {

using nlohmann::json;

class DashboardTest : public ::testing::Test {
 protected:
  void SetUp() override {
    path_ = testing::MakeTempDir() + "/study.db";
    ASSERT_TRUE(testing::CreateFixtureStudy(path_).ok());
  }
  std::string path_;
};

TEST_F(DashboardTest, ServesThePageStatusAndTables) {
  DashboardServer server(path_, {});
  auto port = server.Start();
  ASSERT_TRUE(port.ok()) << port.status().ToString();
  EXPECT_GT(*port, 0);
  EXPECT_EQ(server.url(), "http://127.0.0.1:" + std::to_string(*port) + "/");
  httplib::Client client("127.0.0.1", *port);

  auto page = client.Get("/");
  ASSERT_TRUE(page);
  EXPECT_EQ(page->status, 200);
  EXPECT_NE(page->body.find("/api/fragment"), std::string::npos);
  // The progress bar has a red segment for failed jobs beside the green one.
  EXPECT_NE(page->body.find("#bar-failed { background: #c62828; }"), std::string::npos);
  EXPECT_NE(page->body.find("getElementById(\"bar-failed\").style.width = share(jobs.failed)"),
            std::string::npos);
  // Self-contained: nothing loaded from elsewhere.
  EXPECT_EQ(page->body.find("src=\"http"), std::string::npos);
  EXPECT_EQ(page->body.find("href=\"http"), std::string::npos);

  auto status = client.Get("/api/status");
  ASSERT_TRUE(status);
  ASSERT_EQ(status->status, 200) << status->body;
  const json s = json::parse(status->body);
  EXPECT_EQ(s["source"], "db");
  EXPECT_EQ(s["study"], "fixture");
  EXPECT_EQ(s["jobs"]["failed"], 3);  // std6 seed 3, three densities
  EXPECT_EQ(s["workers_alive"], 1);
  // 3 + 5 x 3 x 2 + 2 x 3 + 3 evaluate-done ... every finished job in 600 s.
  const int64_t finished = s["jobs"]["done"].get<int64_t>() + 3;
  EXPECT_NEAR(s["jobs_per_s"].get<double>(), finished / 600.0, 1e-9);
  EXPECT_TRUE(s["finished"].get<bool>());

  auto tables = client.Get("/api/tables");
  ASSERT_TRUE(tables);
  ASSERT_EQ(tables->status, 200) << tables->body;
  const json t = json::parse(tables->body);
  bool found = false;
  for (const auto& table : t["tables"]) {
    for (const auto& r : table["records"]) {
      if (table["id"] == "table2" && r["variant"] == "cilrs" && r["density"] == "empty") {
        EXPECT_NEAR(r["mean"].get<double>(), 41.2, 1e-9);
        EXPECT_NEAR(r["std"].get<double>(), 8.786353, 1e-6);
        found = true;
      }
    }
  }
  EXPECT_TRUE(found);
  EXPECT_FALSE(t["bars"].empty());
  EXPECT_EQ(t["curves"].size(), 12u);  // 5 + 5 + 2 trained models

  auto fragment = client.Get("/api/fragment");
  ASSERT_TRUE(fragment);
  EXPECT_NE(fragment->body.find("<svg class=\"stacked-bars\""), std::string::npos);
  EXPECT_NE(fragment->body.find("<svg class=\"loss-curves\""), std::string::npos);
  EXPECT_NE(fragment->body.find("41.20"), std::string::npos);
  server.Stop();
  server.Stop();  // idempotent
  EXPECT_FALSE(client.Get("/api/status"));
}

// A running job's committed progress reaches the DB-only status (a dashboard in another
// process than the coordinator's), and the page has the table that shows it.
TEST_F(DashboardTest, StatusListsRunningJobsWithTheirProgress) {
  {
    auto db = Db::Open(path_);
    ASSERT_TRUE(db.ok());
    ASSERT_TRUE((*db)
                    ->Exec("INSERT INTO jobs(key, kind, kind_version, seed, spec, state, attempts,"
                           " worker, created_at, stage, variant, training_seed) VALUES ('run1',"
                           " 'train_policy', 1, 4, x'', 'running', 2, 'w7', '2026-01-01', "
                           "'train_policy', 'std6', 4), ('run2', 'evaluate', 1, 5, x'', 'running',"
                           " 1, 'w8', '2026-01-01', 'evaluate', 'std6', 4);"
                           "INSERT INTO job_progress SELECT id, key, 2, 'w7', 240, 400, 0.091,"
                           " 372.0, 41.0, strftime('%Y-%m-%dT%H:%M:%fZ', 'now') FROM jobs"
                           " WHERE key = 'run1'")
                    .ok());
  }
  DashboardServer server(path_, {});
  auto port = server.Start();
  ASSERT_TRUE(port.ok()) << port.status().ToString();
  httplib::Client client("127.0.0.1", *port);
  auto page = client.Get("/");
  ASSERT_TRUE(page);
  EXPECT_NE(page->body.find("table.id = \"running-table\""), std::string::npos);
  EXPECT_NE(page->body.find("showRunning(status.running)"), std::string::npos);
  auto status = client.Get("/api/status");
  ASSERT_TRUE(status);
  ASSERT_EQ(status->status, 200) << status->body;
  const json s = json::parse(status->body);
  ASSERT_EQ(s["running"].size(), 2u) << s.dump();
  const json& r = s["running"][0];
  EXPECT_EQ(r["key"], "run1");
  EXPECT_EQ(r["stage"], "train_policy");
  EXPECT_EQ(r["variant"], "std6");
  EXPECT_EQ(r["training_seed"], 4);
  EXPECT_EQ(r["worker"], "w7");
  EXPECT_EQ(r["step"], 240);
  EXPECT_EQ(r["total_steps"], 400);
  EXPECT_DOUBLE_EQ(r["loss"].get<double>(), 0.091);
  EXPECT_DOUBLE_EQ(r["samples_per_s"].get<double>(), 372.0);
  EXPECT_DOUBLE_EQ(r["eta_s"].get<double>(), 41.0);
  EXPECT_EQ(s["running"][1]["key"], "run2");
  EXPECT_TRUE(s["running"][1]["step"].is_null());
}

// The tables fill in as results arrive: a poll after new episode rows sees them (the
// server's report cache is keyed on the results, not on time).
TEST(Dashboard, TablesFillInAsResultsArrive) {
  const std::string path = testing::MakeTempDir() + "/study.db";
  {
    auto db = Db::Open(path);
    ASSERT_TRUE(db.ok());
    ASSERT_TRUE(testing::WriteFixtureStudy(**db, /*only_cilrs_seeds=*/3).ok());
  }
  DashboardServer server(path, {});
  auto port = server.Start();
  ASSERT_TRUE(port.ok());
  httplib::Client client("127.0.0.1", *port);
  auto cilrs_empty = [&]() -> json {
    auto res = client.Get("/api/tables");
    if (!res || res->status != 200) {
      ADD_FAILURE() << (res ? res->body : "no response");
      return nullptr;
    }
    const json report = json::parse(res->body);
    for (const auto& table : report["tables"]) {
      for (const auto& r : table["records"]) {
        if (table["id"] == "table2" && r["variant"] == "cilrs" && r["density"] == "empty") return r;
      }
    }
    return nullptr;
  };
  json before = cilrs_empty();
  ASSERT_FALSE(before.is_null());
  EXPECT_EQ(before["seeds"], 3);
  EXPECT_EQ(before["planned_seeds"], 5);
  EXPECT_EQ(cilrs_empty(), before);  // unchanged file, same answer (from the cache)
  {
    // The coordinator records seed 4's evaluation: 50 episodes, all successful.
    auto db = Db::Open(path);
    ASSERT_TRUE(db.ok());
    for (int i = 0; i < 50; ++i) {
      ASSERT_TRUE((*db)
                      ->Exec("INSERT INTO episodes(job_key, variant, training_seed, town, "
                             "weather_split, weather, density, repetition, route, outcome, "
                             "steps, distance_m, route_length_m, seed) VALUES "
                             "('evaluate/cilrs/4/empty/0', 'cilrs', 4, 'Town02', 'test', " +
                             std::to_string(i < 25 ? 10 : 14) + ", 'empty', 0, " +
                             std::to_string(i % 25) + ", 'success', 1, 1, 1, 1)")
                      .ok());
    }
  }
  json after = cilrs_empty();
  ASSERT_FALSE(after.is_null());
  EXPECT_EQ(after["seeds"], 4);
  EXPECT_NEAR(after["mean"].get<double>(), (26 + 44 + 42 + 100) / 4.0, 1e-9);
  EXPECT_EQ(after["per_seed"]["4"], 100.0);
}

TEST_F(DashboardTest, UsesTheLiveStatusCallback) {
  DashboardOptions options;
  options.live_status = [] { return std::string(R"({"jobs":{"running":2},"workers_alive":7})"); };
  DashboardServer server(path_, options);
  auto port = server.Start();
  ASSERT_TRUE(port.ok());
  httplib::Client client("127.0.0.1", *port);
  auto status = client.Get("/api/status");
  ASSERT_TRUE(status);
  EXPECT_EQ(json::parse(status->body)["workers_alive"], 7);
}

TEST_F(DashboardTest, ABusyPortIsAClearError) {
  DashboardServer first(path_, {});
  auto port = first.Start();
  ASSERT_TRUE(port.ok());
  DashboardOptions options;
  options.port = *port;
  DashboardServer second(path_, options);
  auto again = second.Start();
  ASSERT_FALSE(again.ok());
  EXPECT_EQ(again.status().code(), StatusCode::kUnavailable);
  EXPECT_NE(again.status().message().find(std::to_string(*port)), std::string::npos);
}

TEST_F(DashboardTest, AMissingFileIsA404NotACrash) {
  DashboardServer server(path_ + ".missing", {});
  auto port = server.Start();
  ASSERT_TRUE(port.ok());
  httplib::Client client("127.0.0.1", *port);
  auto tables = client.Get("/api/tables");
  ASSERT_TRUE(tables);
  EXPECT_EQ(tables->status, 404);
  EXPECT_NE(tables->body.find("cannot open study database"), std::string::npos);
}

}  // namespace
}  // namespace vabs::results
