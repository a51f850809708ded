// The coordinator's state machine (coordinator/dispatcher.h) with an injected clock, as in
// dispatcher_test.cc: prefetch and queue slots, heartbeats and registration, leases restored
// after a restart, stops and releases.
#include <gtest/gtest.h>

#include <variant>

#include "coordinator/dispatcher.h"
#include "tests/coordinator/dispatcher_harness.h"

namespace vabs::coordinator {
namespace {

using std::chrono::milliseconds;
using testing::CountSends;
using testing::Harness;
using testing::Independent;
using testing::WritesOf;

TEST(Dispatcher, PrefetchQueuesASecondJobBehindTheRunningOne) {
  DispatcherOptions o = Harness::Options();
  o.prefetch = 1;
  Harness h(Independent(3), o);
  h.Ready("conn-a", "w1");
  const auto assigned = h.Assign();
  ASSERT_EQ(assigned.size(), 2u);  // one running, one queued; the third waits
  EXPECT_EQ(assigned[0].identity, "conn-a");
  EXPECT_EQ(assigned[1].identity, "conn-a");
  Snapshot s = h.Snap();
  EXPECT_EQ(s.jobs.running, 2);
  EXPECT_EQ(s.queued, 1);
  ASSERT_EQ(s.running.size(), 1u);
  EXPECT_EQ(s.running[0].key, h.spec(assigned[0].job).key());
  // The first ends: the queued one is running now, and the free slot takes the third.
  h.Advance(milliseconds(10));
  h.Result(assigned[0]);
  s = h.Snap();
  ASSERT_EQ(s.running.size(), 1u);
  EXPECT_EQ(s.running[0].key, h.spec(assigned[1].job).key());
  const auto third = h.Assign();
  ASSERT_EQ(third.size(), 1u);
  EXPECT_EQ(h.Snap().queued, 1);
}

TEST(Dispatcher, IdleWorkerFirstThenQueueSlots) {
  DispatcherOptions o = Harness::Options();
  o.prefetch = 1;
  Harness h(Independent(2), o);
  h.Ready("conn-a", "w1");
  h.Ready("conn-b", "w2");
  const auto assigned = h.Assign();
  ASSERT_EQ(assigned.size(), 2u);
  EXPECT_NE(assigned[0].identity, assigned[1].identity);  // no queueing while one idles
}

TEST(Dispatcher, QueuedJobIsHandedBackForAnIdleWorker) {
  DispatcherOptions o = Harness::Options();
  o.prefetch = 1;
  Harness h(Independent(2), o);
  h.Ready("conn-a", "w1");
  const auto assigned = h.Assign();
  ASSERT_EQ(assigned.size(), 2u);
  h.Ready("conn-b", "w2");
  EXPECT_TRUE(h.Assign().empty());  // nothing ready
  h.Take();
  h.d().RebalanceQueuedJobs();
  Actions a = h.Take();
  ASSERT_EQ(a.sends.size(), 1u);
  EXPECT_EQ(a.sends[0].identity, "conn-a");
  const auto& revoke = a.sends[0].message.revoke();
  EXPECT_TRUE(revoke.only_queued());
  ASSERT_EQ(revoke.lease_tokens_size(), 1);
  EXPECT_EQ(revoke.lease_tokens(0), assigned[1].lease_token);
  // Asked once: a second tick does not ask again.
  h.d().RebalanceQueuedJobs();
  EXPECT_TRUE(h.Take().sends.empty());
  // The worker hands it back: not counted, and the idle worker gets it.
  h.Release("conn-a", assigned[1].lease_token, /*leaving=*/false);
  a = h.Take();
  const auto ended = WritesOf<EndAttemptWrite>(a);
  ASSERT_EQ(ended.size(), 1u);
  EXPECT_EQ(ended[0].end, results::AttemptEnd::kInterrupted);
  EXPECT_EQ(ended[0].error, "moved to an idle worker before it started");
  const auto moved = h.Assign();
  ASSERT_EQ(moved.size(), 1u);
  EXPECT_EQ(moved[0].identity, "conn-b");
  EXPECT_EQ(moved[0].job, assigned[1].job);
}

TEST(Dispatcher, HeartbeatNamingAnUnknownLeaseIsToldToDropIt) {
  Harness h(Independent(1));
  h.Ready("conn-a", "w1");
  h.Take();
  h.Heartbeat("conn-a", "w1", {"feedfacefeedface"});
  const Actions a = h.Take();
  ASSERT_EQ(CountSends(a, proto::Envelope::kRevoke), 1);
  EXPECT_EQ(a.sends[0].message.revoke().lease_tokens(0), "feedfacefeedface");
}

TEST(Dispatcher, UnregisteredPeerIsAskedToRegister) {
  Harness h(Independent(1));
  h.Heartbeat("conn-a", "", {});
  const Actions a = h.Take();
  ASSERT_EQ(CountSends(a, proto::Envelope::kIdle), 1);
  EXPECT_TRUE(h.Assign().empty());  // never a job before READY
}

results::StoredJob RunningRow(int64_t id, const std::string& key, const std::string& token,
                     const std::string& worker) {
  results::StoredJob row;
  row.id = id;
  row.key = key;
  row.state = results::JobState::kRunning;
  row.attempts = 1;
  row.lease_token = token;
  row.worker = worker;
  return row;
}

TEST(Dispatcher, RestoredLeaseIsClaimedByTheHeartbeatThatNamesIt) {
  auto plan = Independent(2);
  Harness h(plan, Harness::Options(),
            {RunningRow(1, "job0", "aaaaaaaaaaaaaaaa", "w1"),
             RunningRow(2, "job1", "bbbbbbbbbbbbbbbb", "w1")});
  EXPECT_EQ(h.counts().running, 2);
  EXPECT_EQ(h.d().leases().size(), 2u);
  // The worker reconnects and names only the first: the second is gone, not counted.
  h.Heartbeat("conn-a", "w1", {"aaaaaaaaaaaaaaaa"});
  Actions a = h.Take();
  auto ended = WritesOf<EndAttemptWrite>(a);
  ASSERT_EQ(ended.size(), 1u);
  EXPECT_EQ(ended[0].attempt.lease_token, "bbbbbbbbbbbbbbbb");
  EXPECT_EQ(ended[0].end, results::AttemptEnd::kInterrupted);
  EXPECT_EQ(h.d().leases().at("aaaaaaaaaaaaaaaa").identity, "conn-a");
  // Its result is the holder's.
  proto::Result msg;
  msg.set_lease_token("aaaaaaaaaaaaaaaa");
  msg.mutable_result()->set_key("job0");
  msg.mutable_result()->set_applied_seed(h.spec(0).seed());
  msg.mutable_result()->set_ok(true);
  h.ResultMessage("conn-a", msg);
  a = h.Take();
  EXPECT_TRUE(a.events.empty());
  EXPECT_EQ(h.counts().done, 1);
}

TEST(Dispatcher, RestoredLeaseNotClaimedWithinTheGraceIsRequeued) {
  Harness h(Independent(1), Harness::Options(), {RunningRow(1, "job0", "aaaaaaaaaaaaaaaa", "w1")});
  h.Advance(milliseconds(9000));
  h.d().Expire(h.now);
  EXPECT_TRUE(h.Take().writes.empty());
  h.Advance(milliseconds(1001));
  h.d().Expire(h.now);
  const auto ended = WritesOf<EndAttemptWrite>(h.Take());
  ASSERT_EQ(ended.size(), 1u);
  EXPECT_EQ(ended[0].end, results::AttemptEnd::kInterrupted);
  EXPECT_EQ(h.counts().pending, 1);
}

TEST(Dispatcher, StopTellsHoldersAndInterruptsTheirJobs) {
  DispatcherOptions o = Harness::Options();
  o.prefetch = 1;
  Harness h(Independent(2), o);
  h.Ready("conn-a", "w1");
  ASSERT_EQ(h.Assign().size(), 2u);
  h.Take();
  EXPECT_EQ(h.d().HeldLeases(), 2u);
  h.d().StopHeldJobs(h.now);
  const Actions a = h.Take();
  EXPECT_EQ(CountSends(a, proto::Envelope::kRevoke), 2);
  const auto ended = WritesOf<EndAttemptWrite>(a);
  ASSERT_EQ(ended.size(), 2u);
  for (const auto& e : ended) EXPECT_EQ(e.end, results::AttemptEnd::kInterrupted);
  EXPECT_EQ(h.counts().pending, 2);
  EXPECT_EQ(h.d().HeldLeases(), 0u);
}

TEST(Dispatcher, ReadyFromARestartedWorkerLosesItsOldLeases) {
  Harness h(Independent(1));
  h.Ready("conn-a", "w1");
  auto assigned = h.Assign();
  h.Take();
  h.Ready("conn-b", "w1");  // the same worker id on a new connection
  const Actions a = h.Take();
  const auto ended = WritesOf<EndAttemptWrite>(a);
  ASSERT_EQ(ended.size(), 1u);
  EXPECT_EQ(ended[0].end, results::AttemptEnd::kLost);
  EXPECT_EQ(h.d().workers().count("conn-a"), 0u);
  auto again = h.Assign();
  ASSERT_EQ(again.size(), 1u);
  EXPECT_EQ(again[0].identity, "conn-b");
}

// A job handed to an idle worker starts at once; one queued behind its running job (prefetch)
// has no run start until the worker runs it, and its lease carries the start it got.
TEST(Dispatcher, PrefetchedJobStartsOnlyWhenItsWorkerRunsIt) {
  DispatcherOptions o = Harness::Options();
  o.prefetch = 1;
  Harness h(Independent(2), o);
  h.Ready("conn-a", "w1");
  const auto assigned = h.Assign();
  ASSERT_EQ(assigned.size(), 2u);
  Actions a = h.Take();
  auto started = WritesOf<MarkStartedWrite>(a);
  ASSERT_EQ(started.size(), 1u);
  EXPECT_EQ(started[0].id, h.d().jobs().job(assigned[0].job).id);
  EXPECT_EQ(started[0].attempt, 1);
  EXPECT_EQ(started[0].at, "2026-01-01T00:00:00.000Z");
  // Written after the lease's own row, which clears the run start.
  size_t running_at = a.writes.size(), started_at = a.writes.size();
  for (size_t k = 0; k < a.writes.size(); ++k) {
    if (running_at == a.writes.size() && std::holds_alternative<MarkRunningWrite>(a.writes[k]))
      running_at = k;
    if (std::holds_alternative<MarkStartedWrite>(a.writes[k])) started_at = k;
  }
  EXPECT_LT(running_at, started_at);
  EXPECT_EQ(h.d().leases().at(assigned[1].lease_token).attempt.run_started_at, "");
  // Its heartbeats name both: the queued one still waits.
  h.Advance(milliseconds(1000));
  h.Heartbeat("conn-a", "w1", {assigned[0].lease_token, assigned[1].lease_token});
  EXPECT_TRUE(WritesOf<MarkStartedWrite>(h.Take()).empty());
  EXPECT_EQ(h.Snap().queued, 1);
  // The running one ends: the queued one runs from now.
  h.Advance(milliseconds(4000));
  h.d().SetWallTime("2026-01-01T00:00:05.000Z");
  h.Result(assigned[0]);
  started = WritesOf<MarkStartedWrite>(h.Take());
  ASSERT_EQ(started.size(), 1u);
  EXPECT_EQ(started[0].id, h.d().jobs().job(assigned[1].job).id);
  EXPECT_EQ(started[0].at, "2026-01-01T00:00:05.000Z");
  EXPECT_EQ(h.d().leases().at(assigned[1].lease_token).attempt.run_started_at,
            "2026-01-01T00:00:05.000Z");
  EXPECT_EQ(h.Snap().queued, 0);
  // Its end carries that start (the attempt's work runs from it).
  h.Release("conn-a", assigned[1].lease_token, /*leaving=*/true);
  const auto ended = WritesOf<EndAttemptWrite>(h.Take());
  ASSERT_EQ(ended.size(), 1u);
  EXPECT_EQ(ended[0].attempt.run_started_at, "2026-01-01T00:00:05.000Z");
}

// After a restart, a lease the file has queued on its worker (no run start) is not running:
// not in the running list, not timed, and it starts when its worker names it as its running
// job, not when the heartbeat claims it.
TEST(Dispatcher, RestoredQueuedLeaseStartsWhenItsWorkerNamesIt) {
  results::StoredJob ran = RunningRow(1, "job0", "aaaaaaaaaaaaaaaa", "w1");
  ran.run_started_at = "2025-12-31T23:00:00.000Z";
  const results::StoredJob queued = RunningRow(2, "job1", "bbbbbbbbbbbbbbbb", "w1");
  Harness h(Independent(2), Harness::Options(), {ran, queued});
  EXPECT_EQ(h.d().leases().at("aaaaaaaaaaaaaaaa").attempt.run_started_at,
            "2025-12-31T23:00:00.000Z");
  Snapshot s = h.Snap();
  ASSERT_EQ(s.running.size(), 1u);
  EXPECT_EQ(s.running[0].key, "job0");
  EXPECT_EQ(s.queued, 1);
  h.Heartbeat("conn-a", "w1", {"aaaaaaaaaaaaaaaa", "bbbbbbbbbbbbbbbb"});
  Actions a = h.Take();
  EXPECT_TRUE(WritesOf<MarkStartedWrite>(a).empty());  // the first started before the restart
  EXPECT_TRUE(WritesOf<EndAttemptWrite>(a).empty());
  h.d().SetWallTime("2026-01-01T00:00:07.000Z");
  proto::Result msg;
  msg.set_lease_token("aaaaaaaaaaaaaaaa");
  msg.mutable_result()->set_key("job0");
  msg.mutable_result()->set_applied_seed(h.spec(0).seed());
  msg.mutable_result()->set_ok(true);
  h.ResultMessage("conn-a", msg);
  const auto started = WritesOf<MarkStartedWrite>(h.Take());
  ASSERT_EQ(started.size(), 1u);
  EXPECT_EQ(started[0].id, 2);
  EXPECT_EQ(started[0].attempt, 1);
  EXPECT_EQ(started[0].at, "2026-01-01T00:00:07.000Z");
  s = h.Snap();
  ASSERT_EQ(s.running.size(), 1u);
  EXPECT_EQ(s.running[0].key, "job1");
}

// SIGTERM between reconnects: the worker names its leases on a fresh connection and releases
// from there; it leaves the connection it registered on too, and every lease of both goes back.
TEST(Dispatcher, ReleaseFromAFreshConnectionFreesTheLeasesOfTheRegisteredOne) {
  DispatcherOptions o = Harness::Options();
  o.prefetch = 1;
  Harness h(Independent(2), o);
  h.Ready("conn-a", "w1");
  const auto assigned = h.Assign();
  ASSERT_EQ(assigned.size(), 2u);
  h.Take();
  // The new connection names only its running job before the RELEASE; the queued one is still
  // on the first connection.
  h.Heartbeat("conn-b", "w1", {assigned[0].lease_token});
  EXPECT_EQ(h.d().leases().at(assigned[0].lease_token).identity, "conn-b");
  EXPECT_EQ(h.d().leases().at(assigned[1].lease_token).identity, "conn-a");
  h.Take();
  h.Release("conn-b", assigned[0].lease_token, /*leaving=*/true);
  const Actions a = h.Take();
  const auto ended = WritesOf<EndAttemptWrite>(a);
  ASSERT_EQ(ended.size(), 2u);
  for (const auto& e : ended) {
    EXPECT_EQ(e.end, results::AttemptEnd::kPreempted);
    EXPECT_FALSE(e.final);
  }
  EXPECT_EQ(ended[0].attempt.lease_token, assigned[0].lease_token);
  EXPECT_EQ(ended[1].attempt.lease_token, assigned[1].lease_token);
  // Recorded gone once, from what it registered with.
  const auto gone = WritesOf<WorkerWrite>(a);
  ASSERT_EQ(gone.size(), 1u);
  EXPECT_EQ(gone[0].id, "w1");
  EXPECT_EQ(gone[0].state, "gone");
  EXPECT_EQ(gone[0].hostname, "host");
  EXPECT_TRUE(h.d().leases().empty());
  EXPECT_TRUE(h.d().workers().empty());
  EXPECT_EQ(h.d().HeldLeases(), 0u);
  EXPECT_EQ(h.counts().pending, 2);
  // Another worker gets both, without waiting for the old connection to expire.
  h.Ready("conn-c", "w2");
  EXPECT_EQ(h.Assign().size(), 2u);
}

}  // namespace
}  // namespace vabs::coordinator
