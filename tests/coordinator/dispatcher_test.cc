// The coordinator's state machine (coordinator/dispatcher.h) driven by plain calls with an
// injected clock: no process, no socket, no sleep. Each test reads the Actions it returns.
#include "coordinator/dispatcher.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <variant>

#include "shared/log.h"

namespace vabs::coordinator {
namespace {

using std::chrono::milliseconds;
using std::chrono::seconds;

proto::JobSpec Spec(const std::string& key, const std::string& stage,
                    std::vector<std::string> inputs = {}) {
  proto::JobSpec spec;
  spec.set_key(key);
  spec.set_seed(std::hash<std::string>{}(key) % 1000);
  spec.set_kind(proto::NOOP);
  spec.mutable_labels()->set_stage(stage);
  for (auto& in : inputs) spec.add_input_keys(in);
  return spec;
}

// A dispatcher over `plan`, with rows as a fresh study file would give (ids 1, 2, ...).
class Harness {
 public:
  explicit Harness(std::vector<proto::JobSpec> plan, DispatcherOptions options = Options(),
                   std::vector<results::StoredJob> rows = {})
      : plan_(std::move(plan)), d_(options, nullptr) {
    SetLogLevel(LogLevel::kError);  // the random test loses thousands of leases
    d_.jobs().Reserve(plan_.size());
    for (const auto& spec : plan_) d_.jobs().AddPlanned(spec, 1.0);
    if (rows.empty()) {
      for (size_t i = 0; i < plan_.size(); ++i) {
        results::StoredJob row;
        row.id = static_cast<int64_t>(i + 1);
        row.key = plan_[i].key();
        rows.push_back(row);
      }
    }
    for (const auto& row : rows) d_.Restore(row, now);
    d_.FinishBuilding();
    d_.SetWallTime("2026-01-01T00:00:00.000Z");
  }
  static DispatcherOptions Options() {
    DispatcherOptions o;
    o.heartbeat_interval = milliseconds(1000);
    o.liveness = 3;
    o.resume_grace = milliseconds(10000);
    o.prefetch = 0;
    o.max_attempts = 3;
    o.token_seed = 42;
    return o;
  }

  Dispatcher& d() { return d_; }
  const proto::JobSpec& spec(uint32_t i) const { return plan_[i]; }
  void Advance(milliseconds dt) { now += dt; }

  void Ready(const std::string& identity, const std::string& worker_id) {
    proto::Ready ready;
    ready.set_worker_id(worker_id);
    ready.set_hostname("host");
    ready.set_threads(1);
    d_.Touch(identity, now);
    d_.OnReady(identity, ready, now);
  }
  void Heartbeat(const std::string& identity, const std::string& worker_id,
                 const std::vector<std::string>& tokens) {
    proto::Heartbeat hb;
    hb.set_worker_id(worker_id);
    for (const auto& t : tokens) hb.add_lease_tokens(t);
    d_.Touch(identity, now);
    d_.OnHeartbeat(identity, hb, now);
  }
  std::vector<Assignment> Assign() { return d_.AssignReadyJobs(now); }
  // A RESULT for lease `a`: a success with the job's key and seed unless told otherwise;
  // stored successfully when it gets that far.
  void Result(const Assignment& a, bool ok = true, bool deterministic = false,
              std::optional<uint64_t> seed = std::nullopt, Status stored = Status::Ok()) {
    proto::Result msg;
    msg.set_lease_token(a.lease_token);
    auto* r = msg.mutable_result();
    r->set_key(plan_[a.job].key());
    r->set_applied_seed(seed ? *seed : plan_[a.job].seed());
    r->set_ok(ok);
    if (!ok) {
      r->set_error("boom");
      r->set_failure(deterministic ? proto::DETERMINISTIC : proto::TRANSIENT);
    }
    ResultMessage(a.identity, msg, stored);
  }
  void ResultMessage(const std::string& identity, const proto::Result& msg,
                     Status stored = Status::Ok()) {
    d_.Touch(identity, now);
    if (auto to_store = d_.OnResult(identity, msg, now)) {
      d_.ResultStored(*to_store, msg.result(), stored);
    }
  }
  void Release(const std::string& identity, const std::string& token, bool leaving) {
    proto::Release msg;
    msg.set_lease_token(token);
    msg.set_leaving(leaving);
    msg.set_reason("test");
    d_.Touch(identity, now);
    d_.OnRelease(identity, msg, now);
  }
  Actions Take() { return d_.TakeActions(); }
  const StateCounts& counts() const { return d_.jobs().counts(); }
  Snapshot Snap() const {
    Snapshot s;
    d_.FillSnapshot(now, &s);
    return s;
  }

  Clock::time_point now = Clock::time_point{} + std::chrono::hours(1);

 private:
  std::vector<proto::JobSpec> plan_;
  Dispatcher d_;
};

template <typename T>
std::vector<T> WritesOf(const Actions& a) {
  std::vector<T> out;
  for (const auto& w : a.writes) {
    if (auto* t = std::get_if<T>(&w)) out.push_back(*t);
  }
  return out;
}

std::vector<std::string> EventKinds(const Actions& a) {
  std::vector<std::string> kinds;
  for (const auto& e : a.events) kinds.push_back(e.kind);
  return kinds;
}

int CountSends(const Actions& a, proto::Envelope::BodyCase body) {
  int n = 0;
  for (const auto& s : a.sends) n += s.message.body_case() == body;
  return n;
}

std::vector<proto::JobSpec> Independent(int n) {
  std::vector<proto::JobSpec> plan;
  for (int i = 0; i < n; ++i) plan.push_back(Spec("job" + std::to_string(i), "noop"));
  return plan;
}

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
