// The coordinator's state store writes the rows a result carries into the study file's tables.
#include "results/state_store.h"

#include <gtest/gtest.h>
#include <stdlib.h>

#include <ctime>
#include <filesystem>

#include "results/db.h"
#include "shared/job_key.h"

namespace vabs::results {
namespace {

class StateStoreTest : public ::testing::Test {
 protected:
  void SetUp() override {
    char tmpl[] = "/tmp/vabs_state_store_XXXXXX";
    ASSERT_NE(mkdtemp(tmpl), nullptr);
    dir_ = tmpl;
    db_path_ = dir_ + "/study.db";
  }
  void TearDown() override { std::filesystem::remove_all(dir_); }

  std::string dir_;
  std::string db_path_;
};

proto::JobSpec EvaluateJob() {
  proto::JobSpec spec;
  spec.set_kind(proto::EVALUATE);
  spec.set_seed(7);
  auto* p = spec.mutable_evaluate();
  p->set_town("Town02");
  p->set_density(proto::REGULAR);
  auto* l = spec.mutable_labels();
  l->set_stage("evaluate");
  l->set_variant("priv6");
  l->set_training_seed(2);
  l->set_has_training_seed(true);
  l->set_density(proto::REGULAR);
  l->set_town("Town02");
  l->set_weather_split("test");
  FinalizeJobSpec(&spec);
  return spec;
}

TEST_F(StateStoreTest, DoneResultWritesEpisodesCurvesPerceptionAndAnnotationCost) {
  const std::string spec_text =
      "name: \"t\" seed: 1 variant { name: \"priv6\" privileged { classes: SIX } }\n"
      "variant { name: \"std6\" standard { classes: SIX labelled_images: 400 } }\n";
  const proto::JobSpec job = EvaluateJob();
  {
    auto store = StateStore::Open(db_path_);
    ASSERT_TRUE(store.ok()) << store.status().ToString();
    auto study = (*store)->RegisterStudy("t", 1, spec_text, {job});
    ASSERT_TRUE(study.ok()) << study.status().ToString();
    auto jobs = (*store)->LoadJobs(*study);
    ASSERT_TRUE(jobs.ok());
    ASSERT_EQ(jobs->size(), 1u);
    const int64_t id = (*jobs)[0].id;

    proto::JobResult result;
    result.set_key(job.key());
    result.set_ok(true);
    result.set_applied_seed(7);
    for (int route = 0; route < 4; ++route) {
      auto* e = result.add_episodes();
      e->set_route(route);
      e->set_weather(10);
      e->set_outcome(route == 3 ? proto::COLLISION_VEHICLE : proto::SUCCESS);
      e->set_steps(100 + route);
      e->set_distance_m(50.0);
      e->set_route_length_m(60.0);
    }
    auto* c = result.add_curve();
    c->set_step(10);
    c->set_loss(0.5);
    auto* m = result.add_perception();
    m->set_name("miou");
    m->set_value(0.75);
    Attempt attempt{1, "w0", "lease-1", NowIso(), {}};
    ASSERT_TRUE((*store)->MarkRunning(id, 1, "w0", "lease-1").ok());
    ASSERT_TRUE((*store)->MarkDone(id, job.key(), attempt, result).ok());
    ASSERT_TRUE((*store)->Commit().ok());
  }
  auto db = results::Db::Open(db_path_, {.read_only = true});
  ASSERT_TRUE(db.ok()) << db.status().ToString();
  EXPECT_EQ(*(*db)->QueryInt("SELECT count(*) FROM episodes WHERE variant='priv6' AND "
                             "training_seed=2 AND density='regular' AND town='Town02' AND "
                             "weather_split='test'"),
            4);
  EXPECT_EQ(*(*db)->QueryInt("SELECT count(*) FROM episodes WHERE outcome='collision_vehicle'"), 1);
  EXPECT_EQ(*(*db)->QueryInt("SELECT CAST(round(success) AS INTEGER) FROM seed_rates"), 75);
  EXPECT_EQ(*(*db)->QueryInt("SELECT count(*) FROM training_curves WHERE training_seed=2"), 1);
  EXPECT_EQ(*(*db)->QueryInt("SELECT count(*) FROM perception_metrics WHERE name='miou'"), 1);
  EXPECT_EQ(*(*db)->QueryInt("SELECT CAST(round(hours) AS INTEGER) FROM annotation_cost "
                             "WHERE variant='std6'"),
            200);
}

// An ISO time `s` seconds ago, as NowIso writes it.
std::string IsoSecondsAgo(int s) {
  const std::time_t t = std::time(nullptr) - s;
  std::tm tm;
  gmtime_r(&t, &tm);
  char buf[40];
  std::strftime(buf, sizeof(buf), "%Y-%m-%dT%H:%M:%S.000Z", &tm);
  return buf;
}

// A job preempted after 30 s of work, then finished by a second attempt whose result a
// restarted coordinator imported (its worker finished while no coordinator ran): the record
// keeps both attempts' work, and the job's compute time is their sum. An attempt that never
// started (queued on its worker) did no work.
TEST_F(StateStoreTest, EveryAttemptKeepsItsWorkAndTheJobSumsThem) {
  const proto::JobSpec job = EvaluateJob();
  auto store = StateStore::Open(db_path_);
  ASSERT_TRUE(store.ok()) << store.status().ToString();
  auto study = (*store)->RegisterStudy("t", 1, "name: \"t\" seed: 1", {job});
  ASSERT_TRUE(study.ok()) << study.status().ToString();
  const int64_t id = (*(*store)->LoadJobs(*study))[0].id;

  // Attempt 1: handed out, queued, moved to another worker before it started.
  ASSERT_TRUE((*store)->MarkRunning(id, 1, "w0", "lease-1").ok());
  const Attempt queued{1, "w0", "lease-1", IsoSecondsAgo(40), ""};
  ASSERT_TRUE((*store)
                  ->EndAttempt(id, job.key(), queued, AttemptEnd::kInterrupted,
                               "moved to an idle worker before it started", false)
                  .ok());
  // Attempt 2: ran 30 s, preempted.
  ASSERT_TRUE((*store)->MarkRunning(id, 2, "w1", "lease-2").ok());
  ASSERT_TRUE((*store)->MarkStarted(id, 2, IsoSecondsAgo(30)).ok());
  auto rows = (*store)->LoadJobs(*study);
  ASSERT_TRUE(rows.ok());
  const Attempt preempted{2, "w1", "lease-2", IsoSecondsAgo(31), (*rows)[0].run_started_at};
  EXPECT_FALSE(preempted.run_started_at.empty());
  ASSERT_TRUE((*store)
                  ->EndAttempt(id, job.key(), preempted, AttemptEnd::kPreempted,
                               "preempted: SIGTERM", false)
                  .ok());
  // Attempt 3: resumed, finished in 12.5 s (its worker's measure) during an outage; imported.
  ASSERT_TRUE((*store)->MarkRunning(id, 3, "w2", "lease-3").ok());
  const Attempt last{3, "w2", "lease-3", IsoSecondsAgo(20), IsoSecondsAgo(20)};
  proto::JobResult result;
  result.set_key(job.key());
  result.set_ok(true);
  result.set_applied_seed(7);
  result.set_wall_s(12.5);
  ASSERT_TRUE((*store)->ImportDone(id, job.key(), result, &last).ok());
  ASSERT_TRUE((*store)->Commit().ok());

  auto db = results::Db::Open(db_path_, {.read_only = true});
  ASSERT_TRUE(db.ok()) << db.status().ToString();
  auto attempt_s = [&](int n) {
    auto q = (*db)->Prepare("SELECT wall_s FROM job_attempts WHERE attempt = ?1");
    EXPECT_TRUE(q.ok());
    q->Bind(1, n);
    auto row = q->Step();
    EXPECT_TRUE(row.ok() && *row) << "attempt " << n;
    return q->ColumnDouble(0);
  };
  EXPECT_EQ(attempt_s(1), 0.0);
  EXPECT_NEAR(attempt_s(2), 30.0, 2.0);
  EXPECT_EQ(attempt_s(3), 12.5);
  auto q = (*db)->Prepare("SELECT wall_s FROM jobs WHERE id = ?1");
  ASSERT_TRUE(q.ok());
  q->Bind(1, id);
  ASSERT_TRUE(*q->Step());
  EXPECT_NEAR(q->ColumnDouble(0), 42.5, 2.0);
  EXPECT_DOUBLE_EQ(q->ColumnDouble(0), attempt_s(1) + attempt_s(2) + attempt_s(3));
  // The accepted result keeps its own attempt's time.
  EXPECT_EQ(*(*db)->QueryInt("SELECT CAST(wall_s * 10 AS INTEGER) FROM job_results"), 125);
  EXPECT_EQ(*(*db)->QueryInt("SELECT count(*) FROM job_attempts WHERE run_started_at IS NULL"), 1);
}

}  // namespace
}  // namespace vabs::results
