// Critical-path scheduling: remaining path lengths, the ready queue's order, and a real
// coordinator handing out a long chain before many short independent jobs.
#include "coordinator/scheduler.h"

#include <gtest/gtest.h>

#include <filesystem>

#include <thread>

#include "coordinator/coordinator.h"
#include "coordinator/cost_model.h"
#include "shared/job_key.h"
#include "tests/coordinator/test_worker.h"

namespace vabs::coordinator {
namespace {

TEST(RemainingPath, LongestChainToASink) {
  // 0 -> 1 -> 3, 0 -> 2 -> 3, 4 alone; costs 1, 5, 2, 1, 3.
  const std::vector<std::vector<uint32_t>> dependents = {{1, 2}, {3}, {3}, {}, {}};
  const auto remaining = RemainingPathSeconds(
      {1, 5, 2, 1, 3},
      [&](size_t i) -> const std::vector<uint32_t>& { return dependents[i]; });
  EXPECT_EQ(remaining, (std::vector<double>{7, 6, 3, 1, 3}));
}

TEST(ReadyQueue, HighestPriorityFirstThenFifo) {
  ReadyQueue q;
  q.SetPriorities({1, 5, 1, 1, 5});
  for (uint32_t i : {0, 1, 2, 3}) q.push_back(i);
  q.push_front(4);  // requeued: ahead of its equal (job 1)
  std::vector<uint32_t> order;
  while (!q.empty()) {
    order.push_back(q.front());
    q.pop_front();
  }
  EXPECT_EQ(order, (std::vector<uint32_t>{4, 1, 0, 2, 3}));
  // Re-ranking changes the order of what is queued.
  for (uint32_t i : {0, 1, 2}) q.push_back(i);
  q.SetPriorities({0, 0, 9});
  EXPECT_EQ(q.front(), 2u);
  EXPECT_EQ(q.size(), 3u);
}

proto::JobSpec Sleep(int64_t ms, uint64_t seed, const std::string& stage,
                     const std::vector<std::string>& inputs = {}) {
  proto::JobSpec job;
  job.set_kind(proto::SLEEP);
  job.mutable_sleep()->set_ms(ms);
  job.set_seed(seed);
  job.mutable_labels()->set_stage(stage);
  for (const auto& k : inputs) job.add_input_keys(k);
  FinalizeJobSpec(&job);
  return job;
}

std::string TempDb(const std::string& name) {
  const char* tmp = std::getenv("TMPDIR");
  std::string pattern = std::string(tmp && *tmp ? tmp : "/tmp") + "/vabs_sched_XXXXXX";
  VABS_CHECK(mkdtemp(pattern.data()) != nullptr);
  return pattern + "/" + name;
}

// Eight short jobs planned first, then a chain of three long ones. Plan order (FIFO) would
// hand out the short ones first; by critical path the chain goes first, each link as soon as
// it is ready, and the short jobs fill in after.
TEST(CriticalPathScheduling, TheLongChainStartsFirst) {
  StudyInput study;
  study.name = "chain";
  study.seed = 1;
  study.spec_text = "chain test";
  for (int i = 0; i < 8; ++i) study.jobs.push_back(Sleep(10, 100 + i, "short"));
  study.jobs.push_back(Sleep(300, 1, "chain"));
  study.jobs.push_back(Sleep(300, 2, "chain", {study.jobs.back().key()}));
  study.jobs.push_back(Sleep(300, 3, "chain", {study.jobs.back().key()}));
  const std::vector<std::string> chain = {study.jobs[8].key(), study.jobs[9].key(),
                                          study.jobs[10].key()};
  CoordinatorOptions options;
  options.db_path = TempDb("chain.db");
  options.prefetch = 0;  // one job at a time: the order is the scheduler's alone
  auto coordinator = Coordinator::Create(options, std::move(study));
  ASSERT_TRUE(coordinator.ok()) << coordinator.status().ToString();
  Status run;
  std::thread serve([&] { run = (*coordinator)->Run(); });
  testing::TestWorker worker((*coordinator)->endpoint(), 1);
  const bool served = worker.Serve();
  serve.join();
  ASSERT_TRUE(served);
  ASSERT_TRUE(run.ok()) << run.ToString();
  const auto& got = worker.assigned();
  ASSERT_EQ(got.size(), 11u);
  for (int i = 0; i < 3; ++i) EXPECT_EQ(got[i].key(), chain[i]) << "position " << i;
  for (int i = 3; i < 11; ++i) EXPECT_EQ(got[i].labels().stage(), "short");
  coordinator->reset();
  std::filesystem::remove_all(std::filesystem::path(options.db_path).parent_path());
}

TEST(CostModel, WorkAndStaticRates) {
  proto::JobSpec eval;
  eval.set_kind(proto::EVALUATE);
  eval.mutable_evaluate()->set_routes(25);
  eval.mutable_evaluate()->add_weathers(10);
  eval.mutable_evaluate()->add_weathers(14);
  eval.mutable_evaluate()->set_density(proto::DENSE);
  const JobWork w = WorkOf(eval);
  EXPECT_EQ(w.kind, "evaluate");
  EXPECT_EQ(w.unit, "episode step");
  EXPECT_DOUBLE_EQ(w.units, 25 * 2 * 1922.0);
  EXPECT_NEAR(EstimateSeconds(w), 25 * 2 * 1922.0 * 0.6e-3, 1e-9);
  // A ResNet-18 policy at 200x88: the render a third at 4x the pixels, the policy two thirds
  // at 4 x 23.
  WorkInput big;
  big.width = 200;
  big.height = 88;
  big.backbone = "resnet18";
  EXPECT_NEAR(WorkOf(eval, big).units, 25 * 2 * 1922.0 * (4.0 / 3 + 2.0 * 92 / 3), 1e-6);
  proto::JobSpec train;
  train.set_kind(proto::TRAIN_POLICY);
  train.mutable_train_policy()->mutable_policy()->set_iterations(5000);
  train.mutable_train_policy()->mutable_policy()->set_batch(120);
  EXPECT_DOUBLE_EQ(WorkOf(train).units, 600000.0);
  train.mutable_train_policy()->mutable_policy()->set_backbone("resnet18");
  EXPECT_DOUBLE_EQ(WorkOf(train, big).units, 600000.0 * 92);
  EXPECT_DOUBLE_EQ(PolicyCostFactor("resnet34", 100, 44), 46.0);
  EXPECT_DOUBLE_EQ(ThreadSpeedup(1), 1.0);
  EXPECT_DOUBLE_EQ(ThreadSpeedup(2), 1.43);
  for (const auto& kind : {"collect", "train_perception", "abstract", "train_policy", "evaluate"}) {
    const Rate r = StaticRate(kind);
    EXPECT_GT(r.seconds_per_unit, 0) << kind;
    EXPECT_EQ(r.source.rfind("estimate", 0), 0u) << kind;
    EXPECT_FALSE(r.measured);
  }
}

}  // namespace
}  // namespace vabs::coordinator
