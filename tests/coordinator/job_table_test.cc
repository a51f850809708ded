// The job table (coordinator/job_table.h) on its own: readiness, retries, blocked dependents,
// priorities calibrated by finished jobs, and jobs added while the study runs.
#include "coordinator/job_table.h"

#include <gtest/gtest.h>

#include "shared/log.h"

namespace vabs::coordinator {
namespace {

proto::JobSpec Spec(const std::string& key, const std::string& stage,
                    std::vector<std::string> inputs = {}, proto::JobKind kind = proto::NOOP) {
  proto::JobSpec spec;
  spec.set_key(key);
  spec.set_kind(kind);
  spec.mutable_labels()->set_stage(stage);
  for (auto& in : inputs) spec.add_input_keys(in);
  return spec;
}

results::StoredJob Row(int64_t id, const std::string& key,
                       results::JobState state = results::JobState::kPending) {
  results::StoredJob row;
  row.id = id;
  row.key = key;
  row.state = state;
  return row;
}

// a -> b -> c, and d alone; costs 1, 1, 1 and 10.
JobTable Chain(std::vector<results::StoredJob> rows = {}) {
  SetLogLevel(LogLevel::kError);
  JobTable t(/*max_attempts=*/2, nullptr);
  t.Reserve(4);
  t.AddPlanned(Spec("a", "collect"), 1);
  t.AddPlanned(Spec("b", "train", {"a"}), 1);
  t.AddPlanned(Spec("c", "eval", {"b"}), 1);
  t.AddPlanned(Spec("d", "eval"), 10);
  if (rows.empty()) rows = {Row(1, "a"), Row(2, "b"), Row(3, "c"), Row(4, "d")};
  for (const auto& row : rows) t.Restore(*t.Find(row.key), row);
  return t;
}

std::vector<uint32_t> Drain(JobTable& t) {
  std::vector<uint32_t> out;
  while (t.HasReady()) {
    const uint32_t i = t.PopReady();
    t.Start(i);
    out.push_back(i);
  }
  return out;
}

TEST(JobTable, OnlyJobsWhoseInputsAreDoneAreReadyLongestPathFirst) {
  JobTable t = Chain();
  Actions out;
  t.FinishBuilding(&out);
  EXPECT_TRUE(out.empty());
  EXPECT_EQ(t.counts().pending, 4);
  // d (10 s) outranks a (3 s of chain).
  EXPECT_EQ(Drain(t), (std::vector<uint32_t>{3, 0}));
  t.Complete(0, 1.0);
  EXPECT_EQ(Drain(t), (std::vector<uint32_t>{1}));
  EXPECT_EQ(t.counts().done, 1);
  EXPECT_EQ(t.counts().running, 2);
  EXPECT_EQ(t.stage_counts()[0].done, 1);  // collect
}

TEST(JobTable, ResumedFailureBlocksItsPendingDependents) {
  JobTable t =
      Chain({Row(1, "a", results::JobState::kFailed), Row(2, "b"), Row(3, "c"), Row(4, "d")});
  Actions out;
  t.FinishBuilding(&out);
  ASSERT_EQ(out.writes.size(), 2u);
  EXPECT_EQ(std::get<MarkBlockedWrite>(out.writes[0]).id, 2);
  EXPECT_EQ(std::get<MarkBlockedWrite>(out.writes[1]).error, "blocked: input b (train) failed");
  EXPECT_EQ(t.counts().failed, 3);
  EXPECT_EQ(Drain(t), (std::vector<uint32_t>{3}));
}

TEST(JobTable, RequeuedJobGoesFirstAndFailsAtMaxAttempts) {
  JobTable t = Chain();
  Actions out;
  t.FinishBuilding(&out);
  EXPECT_EQ(Drain(t), (std::vector<uint32_t>{3, 0}));
  t.FailAttempt(0, results::Attempt{1, "w", "t1", "", ""}, results::AttemptEnd::kLost, "lost: x",
                false, &out);
  ASSERT_TRUE(t.HasReady());
  EXPECT_EQ(t.PopReady(), 0u);
  EXPECT_EQ(t.Start(0), 2);
  t.FailAttempt(0, results::Attempt{2, "w", "t2", "", ""}, results::AttemptEnd::kFailed, "boom",
                false, &out);
  ASSERT_EQ(out.writes.size(), 4u);  // two attempts, then b and c blocked behind a
  const auto& last = std::get<EndAttemptWrite>(out.writes[1]);
  EXPECT_TRUE(last.final);
  EXPECT_EQ(std::get<MarkBlockedWrite>(out.writes[3]).id, 3);
  EXPECT_EQ(last.error, "boom (gave up after 2 failed attempts)");
  EXPECT_EQ(t.counts().failed, 3);  // a, and b and c behind it
  EXPECT_EQ(t.counts().running, 1);
  EXPECT_FALSE(t.Finished());
  t.Complete(3, 1.0);
  EXPECT_TRUE(t.Finished());
}

TEST(JobTable, FinishedJobsCalibrateTheirStage) {
  SetLogLevel(LogLevel::kError);
  JobTable t(3, nullptr);
  t.Reserve(3);
  t.AddPlanned(Spec("x1", "slow"), 1);
  t.AddPlanned(Spec("x2", "slow"), 1);
  t.AddPlanned(Spec("y", "fast"), 5);
  for (int64_t id : {1, 2, 3}) t.Restore(id - 1, Row(id, ""));
  Actions out;
  t.FinishBuilding(&out);
  ASSERT_TRUE(t.HasReady());
  EXPECT_EQ(t.PopReady(), 2u);  // estimated 5 s against 1 s
  ASSERT_TRUE(t.HasReady());
  const uint32_t first = t.PopReady();
  t.Start(first);
  t.Complete(first, 20.0);  // a "slow" job took 20 s: its stage is re-ranked
  EXPECT_EQ(t.ready().priorities()[1 - first], 20.0);
  EXPECT_EQ(t.ready().priorities()[2], 5.0);
}

TEST(JobTable, GrownJobsKeepTheirKindAndFindTheirInputs) {
  JobTable t = Chain();
  Actions out;
  t.FinishBuilding(&out);
  results::StoredJob row = Row(5, "e");
  const uint32_t e = t.AddGrown(Spec("e", "eval", {"b"}, proto::EVALUATE), row, 1);
  t.UpdatePriorities();
  EXPECT_EQ(t.job(e).kind, proto::EVALUATE);  // the kind's own time limit applies
  EXPECT_EQ(t.job(e).inputs, std::vector<uint32_t>{1});
  EXPECT_EQ(t.job(e).waiting_inputs, 1);
  EXPECT_EQ(t.counts().pending, 5);
  EXPECT_EQ(Drain(t), (std::vector<uint32_t>{3, 0}));  // e waits for b
}

}  // namespace
}  // namespace vabs::coordinator
