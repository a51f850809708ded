// The coordinator's state machine (coordinator/dispatcher.h) driven by plain calls with an
// injected clock: no process, no socket, no sleep. Each test reads the Actions it returns.
// This file: a job's life (lease, result, expiry, retries, failures, time limit, progress)
// and the invariants under random events; dispatcher_workers_test.cc: queue slots and the
// workers' connections, restarts and stops.
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "coordinator/dispatcher.h"
#include "tests/coordinator/dispatcher_harness.h"

namespace vabs::coordinator {
namespace {

using std::chrono::milliseconds;
using testing::CountSends;
using testing::EventKinds;
using testing::Harness;
using testing::Independent;
using testing::Spec;
using testing::WritesOf;

TEST(Dispatcher, LeaseGrantedToAReadyWorker) {
  Harness h(Independent(1));
  EXPECT_TRUE(h.Assign().empty());  // no worker yet
  h.Ready("conn-a", "w1");
  const auto assigned = h.Assign();
  ASSERT_EQ(assigned.size(), 1u);
  EXPECT_EQ(assigned[0].identity, "conn-a");
  EXPECT_EQ(assigned[0].attempt, 1);
  EXPECT_EQ(assigned[0].lease_token.size(), 16u);
  const Actions a = h.Take();
  ASSERT_EQ(WritesOf<WorkerWrite>(a).size(), 1u);
  EXPECT_EQ(WritesOf<WorkerWrite>(a)[0].state, "idle");
  const auto running = WritesOf<MarkRunningWrite>(a);
  ASSERT_EQ(running.size(), 1u);
  EXPECT_EQ(running[0].id, 1);
  EXPECT_EQ(running[0].worker, "w1");
  EXPECT_EQ(running[0].lease_token, assigned[0].lease_token);
  EXPECT_EQ(h.counts().running, 1);
  EXPECT_EQ(h.counts().pending, 0);
  EXPECT_EQ(h.Snap().running.size(), 1u);
  EXPECT_EQ(h.Snap().running[0].worker, "w1");
  // The worker is busy: nothing more goes out, and a second READY-less peer gets nothing.
  EXPECT_TRUE(h.Assign().empty());
}

TEST(Dispatcher, ResultCompletesTheJobAndFreesTheWorker) {
  Harness h(Independent(2));
  h.Ready("conn-a", "w1");
  auto first = h.Assign();
  ASSERT_EQ(first.size(), 1u);
  h.Take();
  h.Result(first[0]);
  const Actions a = h.Take();
  EXPECT_EQ(CountSends(a, proto::Envelope::kAck), 1);
  EXPECT_TRUE(a.events.empty());
  EXPECT_EQ(h.counts().done, 1);
  auto second = h.Assign();  // no READY needed: the result freed the worker
  ASSERT_EQ(second.size(), 1u);
  EXPECT_NE(second[0].job, first[0].job);
  EXPECT_EQ(h.d().workers().at("conn-a").jobs_done, 1);
}

TEST(Dispatcher, LeaseExpiryRequeuesTheJob) {
  Harness h(Independent(1));
  h.Ready("conn-a", "w1");
  auto assigned = h.Assign();
  ASSERT_EQ(assigned.size(), 1u);
  h.Take();
  // Heartbeats keep it: 2.9 s of silence at a time is within liveness 3 x 1 s.
  for (int k = 0; k < 3; ++k) {
    h.Advance(milliseconds(2900));
    h.d().Expire(h.now);
    h.Heartbeat("conn-a", "w1", {assigned[0].lease_token});
  }
  EXPECT_EQ(h.counts().running, 1);
  EXPECT_TRUE(WritesOf<EndAttemptWrite>(h.Take()).empty());
  // Then silence: the worker and its lease are lost, the job pending again.
  h.Advance(milliseconds(3001));
  h.d().Expire(h.now);
  const Actions a = h.Take();
  const auto ended = WritesOf<EndAttemptWrite>(a);
  ASSERT_EQ(ended.size(), 1u);
  EXPECT_EQ(ended[0].end, results::AttemptEnd::kLost);
  EXPECT_FALSE(ended[0].final);
  EXPECT_EQ(ended[0].attempt.lease_token, assigned[0].lease_token);
  ASSERT_EQ(WritesOf<WorkerWrite>(a).size(), 1u);
  EXPECT_EQ(WritesOf<WorkerWrite>(a)[0].state, "lost");
  EXPECT_EQ(h.counts().pending, 1);
  EXPECT_TRUE(h.d().workers().empty());
  // Another worker gets it, as attempt 2.
  h.Ready("conn-b", "w2");
  auto again = h.Assign();
  ASSERT_EQ(again.size(), 1u);
  EXPECT_EQ(again[0].attempt, 2);
  EXPECT_EQ(again[0].identity, "conn-b");
}

TEST(Dispatcher, RetriesThenGivesUpAfterMaxAttemptsAndBlocksDependents) {
  Harness h({Spec("a", "collect"), Spec("b", "train", {"a"}), Spec("c", "eval", {"b"})});
  h.Ready("conn-a", "w1");
  for (int attempt = 1; attempt <= 3; ++attempt) {
    auto assigned = h.Assign();
    ASSERT_EQ(assigned.size(), 1u) << attempt;
    EXPECT_EQ(assigned[0].job, 0u);  // b and c wait for a
    EXPECT_EQ(assigned[0].attempt, attempt);
    h.Take();
    h.Result(assigned[0], /*ok=*/false);
    const Actions a = h.Take();
    const auto ended = WritesOf<EndAttemptWrite>(a);
    ASSERT_EQ(ended.size(), 1u);
    EXPECT_EQ(ended[0].end, results::AttemptEnd::kFailed);
    EXPECT_EQ(ended[0].final, attempt == 3);
    if (attempt == 3) {
      EXPECT_EQ(ended[0].error, "boom (gave up after 3 failed attempts)");
      const auto blocked = WritesOf<MarkBlockedWrite>(a);
      ASSERT_EQ(blocked.size(), 2u);
      EXPECT_EQ(blocked[0].id, 2);
      EXPECT_EQ(blocked[0].error, "blocked: input a (collect) failed");
      EXPECT_EQ(blocked[1].id, 3);
    }
  }
  EXPECT_EQ(h.counts().failed, 3);
  EXPECT_TRUE(h.d().Finished());
  EXPECT_TRUE(h.Assign().empty());
}

TEST(Dispatcher, DeterministicFailureFailsAtOnce) {
  Harness h(Independent(1));
  h.Ready("conn-a", "w1");
  auto assigned = h.Assign();
  h.Take();
  h.Result(assigned[0], /*ok=*/false, /*deterministic=*/true);
  const auto ended = WritesOf<EndAttemptWrite>(h.Take());
  ASSERT_EQ(ended.size(), 1u);
  EXPECT_TRUE(ended[0].final);
  EXPECT_EQ(ended[0].error, "boom");
  EXPECT_EQ(h.counts().failed, 1);
}

TEST(Dispatcher, PreemptionsDoNotCountTowardMaxAttempts) {
  Harness h(Independent(1));
  for (int k = 0; k < 5; ++k) {
    h.Ready("conn-" + std::to_string(k), "w" + std::to_string(k));
    auto assigned = h.Assign();
    ASSERT_EQ(assigned.size(), 1u);
    h.Release(assigned[0].identity, assigned[0].lease_token, /*leaving=*/true);
    const auto ended = WritesOf<EndAttemptWrite>(h.Take());
    ASSERT_EQ(ended.size(), 1u);
    EXPECT_EQ(ended[0].end, results::AttemptEnd::kPreempted);
    EXPECT_FALSE(ended[0].final);
  }
  EXPECT_EQ(h.counts().pending, 1);
}

TEST(Dispatcher, StaleDuplicateAndForeignResultsAreRefused) {
  Harness h(Independent(2));
  h.Ready("conn-a", "w1");
  h.Ready("conn-b", "w2");
  const auto assigned = h.Assign();
  ASSERT_EQ(assigned.size(), 2u);
  h.Take();
  // A result for a lease that never was: acked (the worker may forget it) and counted.
  proto::Result stale;
  stale.set_lease_token("0123456789abcdef");
  stale.mutable_result()->set_ok(true);
  h.ResultMessage("conn-a", stale);
  Actions a = h.Take();
  EXPECT_EQ(EventKinds(a), std::vector<std::string>{"stale_result"});
  EXPECT_EQ(CountSends(a, proto::Envelope::kAck), 1);
  // A result for another worker's lease: refused, not acked, the job still running.
  const Assignment& b = assigned[0].identity == "conn-b" ? assigned[0] : assigned[1];
  const Assignment& own = assigned[0].identity == "conn-a" ? assigned[0] : assigned[1];
  Assignment forged = b;
  forged.identity = "conn-a";
  h.Result(forged);
  a = h.Take();
  EXPECT_EQ(EventKinds(a), std::vector<std::string>{"result_from_non_holder"});
  EXPECT_EQ(CountSends(a, proto::Envelope::kAck), 0);
  EXPECT_EQ(h.counts().running, 2);
  // The holder's result is taken once; a re-send of it is acked quietly, counted once.
  h.Result(own);
  h.Result(own);
  a = h.Take();
  EXPECT_TRUE(a.events.empty());
  EXPECT_EQ(CountSends(a, proto::Envelope::kAck), 2);
  EXPECT_EQ(h.counts().done, 1);
}

TEST(Dispatcher, ResultThatCannotBeRightFailsTheJob) {
  Harness h(Independent(2));
  h.Ready("conn-a", "w1");
  auto assigned = h.Assign();
  h.Result(assigned[0], true, false, /*seed=*/h.spec(assigned[0].job).seed() + 1);
  Actions a = h.Take();
  EXPECT_EQ(EventKinds(a), std::vector<std::string>{"rejected_result"});
  auto ended = WritesOf<EndAttemptWrite>(a);
  ASSERT_EQ(ended.size(), 1u);
  EXPECT_TRUE(ended[0].final);
  EXPECT_NE(ended[0].error.find("applied seed"), std::string::npos);
  // A result whose rows the store refuses fails the same way.
  assigned = h.Assign();
  ASSERT_EQ(assigned.size(), 1u);
  h.Result(assigned[0], true, false, std::nullopt, Status::InvalidArgument("bad rows"));
  a = h.Take();
  EXPECT_EQ(EventKinds(a), std::vector<std::string>{"rejected_result"});
  ended = WritesOf<EndAttemptWrite>(a);
  ASSERT_EQ(ended.size(), 1u);
  EXPECT_EQ(ended[0].error, "result rejected: bad rows");
  EXPECT_EQ(h.counts().failed, 2);
}

TEST(Dispatcher, JobPastItsTimeLimitIsRevokedAndFails) {
  DispatcherOptions o = Harness::Options();
  o.max_job_s = 10;
  Harness h(Independent(1), o);
  h.Ready("conn-a", "w1");
  auto assigned = h.Assign();
  h.Take();
  for (int k = 0; k < 4; ++k) {  // heartbeats for 8.4 s
    h.Advance(milliseconds(2100));
    h.Heartbeat("conn-a", "w1", {assigned[0].lease_token});
    h.d().Expire(h.now);
  }
  EXPECT_EQ(h.counts().running, 1);
  h.Advance(milliseconds(1700));
  h.Heartbeat("conn-a", "w1", {assigned[0].lease_token});
  h.d().Expire(h.now);
  const Actions a = h.Take();
  EXPECT_EQ(CountSends(a, proto::Envelope::kRevoke), 1);
  const auto ended = WritesOf<EndAttemptWrite>(a);
  ASSERT_EQ(ended.size(), 1u);
  EXPECT_EQ(ended[0].end, results::AttemptEnd::kFailed);
  EXPECT_EQ(ended[0].error, "timed out after 10 s (retry.max_job_s of the study)");
  EXPECT_EQ(h.counts().pending, 1);
}

TEST(Dispatcher, ImportedJobNeedsNoWorker) {
  std::vector<proto::JobSpec> plan = {Spec("a", "collect"), Spec("b", "train", {"a"})};
  Dispatcher d(Harness::Options(), nullptr);
  d.jobs().Reserve(2);
  for (const auto& s : plan) d.jobs().AddPlanned(s, 1.0);
  for (int64_t id : {1, 2}) {
    results::StoredJob row;
    row.id = id;
    row.key = plan[id - 1].key();
    d.Restore(row, Clock::time_point{});
  }
  d.Imported(0);
  d.FinishBuilding();
  EXPECT_EQ(d.jobs().counts().done, 1);
  EXPECT_EQ(d.jobs().imported(), 1);
  EXPECT_TRUE(d.jobs().HasReady());
  EXPECT_EQ(d.jobs().PopReady(), 1u);  // its dependent is ready at once
}

TEST(Dispatcher, ProgressFromTheHolderIsKeptAndBadValuesAreRefused) {
  Harness h(Independent(1));
  h.Ready("conn-a", "w1");
  auto assigned = h.Assign();
  h.Take();
  proto::Progress p;
  p.set_lease_token(assigned[0].lease_token);
  p.set_step(5);
  p.set_total_steps(10);
  p.set_loss(0.5);
  h.d().OnProgress("conn-a", p, h.now);
  Actions a = h.Take();
  auto rows = WritesOf<ProgressWrite>(a);
  ASSERT_EQ(rows.size(), 1u);
  EXPECT_EQ(rows[0].row.step, 5);
  EXPECT_EQ(rows[0].row.worker, "w1");
  EXPECT_EQ(h.Snap().running[0].step, 5);
  p.set_loss(std::nan(""));
  h.d().OnProgress("conn-a", p, h.now);
  p.set_loss(0.1);
  h.Ready("conn-b", "w2");
  h.d().OnProgress("conn-b", p, h.now);  // not the holder
  a = h.Take();
  EXPECT_EQ(EventKinds(a), (std::vector<std::string>{"bad_progress", "progress_from_non_holder"}));
  EXPECT_TRUE(WritesOf<ProgressWrite>(a).empty());
  EXPECT_EQ(h.Snap().running[0].loss, 0.5);
}

// Thousands of random events against invariants: every running job has exactly one lease,
// the counts add up, and the study ends once the workers stop misbehaving.
TEST(Dispatcher, RandomEventsKeepTheInvariants) {
  std::mt19937 rng(7);
  for (int round = 0; round < 20; ++round) {
    std::vector<proto::JobSpec> plan;
    for (int i = 0; i < 30; ++i) {
      std::vector<std::string> inputs;
      if (i >= 5 && rng() % 2) inputs.push_back("j" + std::to_string(rng() % i));
      plan.push_back(Spec("j" + std::to_string(i), "s" + std::to_string(i % 3), inputs));
    }
    DispatcherOptions o = Harness::Options();
    o.prefetch = static_cast<int>(rng() % 3);
    o.max_attempts = 100;
    Harness h(plan, o);
    std::vector<Assignment> out;
    for (int step = 0; step < 400 && !h.d().Finished(); ++step) {
      const int w = static_cast<int>(rng() % 4);
      const std::string conn = "c" + std::to_string(w), id = "w" + std::to_string(w);
      switch (rng() % 8) {
        case 0:
          h.Ready(conn, id);
          break;
        case 1:
          h.Advance(milliseconds(rng() % 4000));
          h.d().Expire(h.now);
          break;
        case 2:
          if (!out.empty()) {
            const size_t k = rng() % out.size();
            h.Release(out[k].identity, out[k].lease_token, rng() % 2);
          }
          break;
        case 3:
          h.d().RebalanceQueuedJobs();
          break;
        default:
          if (!out.empty()) {
            const size_t k = rng() % out.size();
            h.Result(out[k], /*ok=*/rng() % 5 != 0);
            out.erase(out.begin() + static_cast<long>(k));
          }
      }
      for (auto& a : h.Assign()) out.push_back(a);
      h.Take();
      const StateCounts& c = h.counts();
      ASSERT_EQ(c.total(), 30);
      ASSERT_EQ(c.running, static_cast<int64_t>(h.d().leases().size()));
      for (const auto& [token, lease] : h.d().leases()) {
        ASSERT_EQ(h.d().jobs().job(lease.job).state, results::JobState::kRunning);
      }
    }
    // Well-behaved from here on: one worker finishes everything.
    out.clear();
    for (int step = 0; step < 1000 && !h.d().Finished(); ++step) {
      h.Advance(milliseconds(500));
      h.Ready("good", "good");
      h.d().Expire(h.now);
      for (auto& a : h.Assign()) h.Result(a);
      h.Take();
    }
    EXPECT_TRUE(h.d().Finished()) << round;
    EXPECT_EQ(h.counts().done + h.counts().failed, 30);
  }
}

}  // namespace
}  // namespace vabs::coordinator
