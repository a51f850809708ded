// A job that takes its worker down (the crash kind) ends failed after max attempts, with its
// dependents blocked; the coordinator runs in this process, the workers are real processes.
#include <gtest/gtest.h>

#include "coordinator/coordinator.h"
#include "results/db.h"
#include "shared/job_key.h"
#include "tests/e2e/process.h"

namespace vabs::testing {
namespace {

TEST(Orchestrator, CrashJobExhaustsItsAttemptsAndEndsFailed) {
  TempDir dir;
  proto::JobSpec crash;
  crash.set_kind(proto::CRASH);
  crash.mutable_crash();
  crash.set_seed(1);
  crash.mutable_labels()->set_stage("crash");
  FinalizeJobSpec(&crash);
  proto::JobSpec after;
  after.set_kind(proto::NOOP);
  after.mutable_noop();
  after.set_seed(2);
  after.add_input_keys(crash.key());
  after.mutable_labels()->set_stage("after");
  FinalizeJobSpec(&after);
  proto::JobSpec other;
  other.set_kind(proto::NOOP);
  other.mutable_noop();
  other.set_seed(3);
  other.mutable_labels()->set_stage("other");
  FinalizeJobSpec(&other);

  coordinator::CoordinatorOptions options;
  options.db_path = dir / "crash.db";
  options.heartbeat_interval = std::chrono::milliseconds(100);
  options.prefetch = 0;
  coordinator::StudyInput study;
  study.name = "crash";
  study.spec_text = "crash test";
  study.jobs = {crash, after, other};
  study.max_attempts = 3;
  auto c = coordinator::Coordinator::Create(options, study);
  ASSERT_TRUE(c.ok()) << c.status().ToString();
  std::vector<std::unique_ptr<Process>> workers;
  for (int i = 0; i < 4; ++i) {
    workers.push_back(std::make_unique<Process>(
        std::vector<std::string>{"worker", "--connect", (*c)->endpoint(), "--heartbeat-ms", "100"},
        dir / ("w" + std::to_string(i))));
  }
  ASSERT_TRUE((*c)->Run().ok());
  const auto s = (*c)->snapshot();
  EXPECT_EQ(s.jobs.done, 1);
  EXPECT_EQ(s.jobs.failed, 2);
  c->reset();

  results::OpenOptions ro;
  ro.read_only = true;
  auto db = results::Db::Open(dir / "crash.db", ro);
  ASSERT_TRUE(db.ok());
  auto q = (*db)->Prepare("SELECT state, failures, error FROM jobs WHERE key = ?1");
  ASSERT_TRUE(q.ok());
  q->Bind(1, crash.key());
  ASSERT_TRUE(*q->Step());
  EXPECT_EQ(q->ColumnText(0), "failed");
  EXPECT_EQ(q->ColumnInt(1), 3);
  EXPECT_NE(q->ColumnText(2).find("lost"), std::string::npos) << q->ColumnText(2);
  q->Reset();
  q->Bind(1, after.key());
  ASSERT_TRUE(*q->Step());
  EXPECT_EQ(q->ColumnText(0), "failed");
  EXPECT_NE(q->ColumnText(2).find("blocked: input"), std::string::npos);
  int crashed = 0;
  for (auto& w : workers) crashed += w->Wait(std::chrono::seconds(10)) == 128 + SIGABRT;
  EXPECT_EQ(crashed, 3);
}

}  // namespace
}  // namespace vabs::testing
