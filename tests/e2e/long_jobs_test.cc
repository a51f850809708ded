// End-to-end tests of the orchestrator's correctness for long jobs, with real `vabs`
// processes and, where a test needs a message no real worker sends, a hand-written worker on a
// real socket: results are never lost and never crash the coordinator, one message never
// stops a study, no worker idles while another hoards, a late worker never waits forever.
#include <gtest/gtest.h>

#include <algorithm>
#include <cctype>
#include <climits>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "shared/artifact_store.h"
#include "tests/e2e/study_db.h"

namespace vabs::testing {
namespace {

using std::chrono::milliseconds;
using std::chrono::seconds;
using Clock = std::chrono::steady_clock;

std::string Sleep(int ms) { return "synthetic { kind: SLEEP sleep_ms: " + std::to_string(ms) + " }"; }

// The file says "running" when the coordinator queues the ASSIGN; the worker logs "connected"
// when the first frame (that ASSIGN) reaches it. A coordinator killed in between takes the job
// with it, and the worker holds nothing: tests that kill it wait for both.
bool WorkerRunsItsFirstJob(const std::string& db, const Process& worker) {
  return WaitFor([&] {
    return CountState(ReadJobs(db), "running") == 1 &&
           worker.err().find("connected") != std::string::npos;
  });
}

// Starts `vabs coordinator` on an ephemeral loopback port; returns it with its endpoint.
std::unique_ptr<Process> StartCoordinator(const TempDir& dir, const std::vector<std::string>& args,
                                          const std::string& name, std::string* endpoint) {
  std::remove((dir / (name + ".ep")).c_str());
  std::vector<std::string> all = {"coordinator"};
  all.insert(all.end(), args.begin(), args.end());
  if (std::find(args.begin(), args.end(), "--bind") == args.end()) {
    all = Concat(all, {"--bind", "tcp://127.0.0.1:*"});
  }
  all = Concat(Concat(all, {"--endpoint-file", dir / (name + ".ep")}), kFastCoordinator);
  auto p = std::make_unique<Process>(all, dir / (name + ".out"));
  if (endpoint != nullptr) *endpoint = WaitForEndpoint(dir / (name + ".ep"));
  return p;
}

std::string JobError(const std::string& db, const std::string& stage, int n = 0) {
  return QueryText(db, "SELECT coalesce(error, '') FROM jobs WHERE stage = '" + stage +
                           "' ORDER BY key LIMIT 1 OFFSET " + std::to_string(n));
}

int64_t SumFailures(const std::string& db) {
  return QueryInt(db, "SELECT coalesce(sum(failures), 0) FROM jobs");
}

// ---- results are never lost and never crash the coordinator ------------------------------------

TEST(LongJobs, BadResultIsItsJobsFailureAndTheCoordinatorKeepsServing) {
  TempDir dir;
  const std::string spec = dir / "study.textproto";
  // collect -> train_policy x 3 -> evaluate x 3.
  WriteText(spec, SmallStudy("badresult", Sleep(10), 3, "[EMPTY]"));
  const std::string db = dir / "study.db";
  std::string ep;
  auto coordinator = StartCoordinator(dir, {spec, "--db", db, "--prefetch", "0"}, "c", &ep);
  ASSERT_FALSE(ep.empty()) << coordinator->err();
  FakeWorker w(ep, "hand");
  w.SendReady();
  // collect: a good result.
  auto a = w.Next(proto::Envelope::kAssign);
  ASSERT_TRUE(a);
  proto::JobResult good;
  good.set_ok(true);
  good.set_digest("abc");
  w.SendResult(a->assign(), good);
  ASSERT_TRUE(w.Next(proto::Envelope::kAck));
  // The three trainings: a NaN metric, an episode without an outcome, a NaN training loss.
  for (int i = 0; i < 3; ++i) {
    a = w.Next(proto::Envelope::kAssign);
    ASSERT_TRUE(a) << "assignment " << i << "; " << coordinator->err();
    proto::JobResult bad;
    bad.set_ok(true);
    if (i == 0) {
      auto* m = bad.add_metrics();
      m->set_name("miou");
      m->set_value(std::nan(""));
    } else if (i == 1) {
      auto* e = bad.add_episodes();
      e->set_route(3);
      e->set_weather(10);
    } else {
      auto* p = bad.add_curve();
      p->set_step(500);
      p->set_loss(std::nan(""));
    }
    w.SendResult(a->assign(), bad);
    ASSERT_TRUE(w.Next(proto::Envelope::kAck)) << coordinator->err();
  }
  // Every job is decided (the evaluations are blocked), so the study ends: exit 1, no crash.
  ASSERT_EQ(coordinator->Wait(seconds(20)), 1) << coordinator->err();
  EXPECT_EQ(coordinator->err().find("constraint failed"), std::string::npos) << coordinator->err();
  EXPECT_EQ(QueryInt(db, "SELECT count(*) FROM jobs WHERE stage = 'collect_control' AND state = "
                         "'done'"),
            1);
  std::string errors;
  for (int i = 0; i < 3; ++i) errors += JobError(db, "train_policy", i) + "\n";
  EXPECT_NE(errors.find("metric miou is NaN"), std::string::npos) << errors;
  EXPECT_NE(errors.find("episode 0 (route 3, weather 10) has no outcome"), std::string::npos)
      << errors;
  EXPECT_NE(errors.find("training loss at step 500 is NaN"), std::string::npos) << errors;
  // A bad result is deterministic: one attempt each, not retried.
  EXPECT_EQ(QueryInt(db, "SELECT max(attempts) FROM jobs WHERE stage = 'train_policy'"), 1);
  EXPECT_EQ(QueryInt(db, "SELECT count(*) FROM episodes"), 0);
  EXPECT_EQ(QueryInt(db, "SELECT count(*) FROM jobs WHERE error LIKE 'blocked:%'"), 3);
}

TEST(LongJobs, RestartImportsTheStoredResultOfAJobTheFileSaysIsRunning) {
  TempDir dir;
  const std::string db = dir / "study.db", store = dir / "store";
  std::string ep;
  auto c1 = StartCoordinator(dir, {"--noop-jobs", "1", "--db", db, "--store", store}, "c1", &ep);
  ASSERT_FALSE(ep.empty()) << c1->err();
  FakeWorker w(ep, "hand");
  w.SendReady();
  auto a = w.Next(proto::Envelope::kAssign);
  ASSERT_TRUE(a) << c1->err();
  // The worker stores its verified result; the coordinator dies before the RESULT arrives.
  const ArtifactStore artifacts(store);
  auto staging = artifacts.CreateStaging(a->assign().job().key());
  ASSERT_TRUE(staging.ok());
  proto::JobResult r;
  r.set_key(a->assign().job().key());
  r.set_ok(true);
  r.set_applied_seed(a->assign().job().seed());
  r.set_digest("stored");
  ASSERT_TRUE(artifacts.Commit(*staging, r.key(), &r).ok());
  c1->Signal(SIGKILL);
  ASSERT_EQ(c1->Wait(), 128 + SIGKILL);
  ASSERT_EQ(QueryInt(db, "SELECT count(*) FROM jobs WHERE state = 'running'"), 1);
  // No worker now: the restarted coordinator finds the result and finishes at once.
  auto c2 = StartCoordinator(dir, {"--noop-jobs", "1", "--db", db, "--store", store, "--json"},
                             "c2", nullptr);
  ASSERT_EQ(c2->Wait(seconds(10)), 0) << c2->err();
  EXPECT_NE(c2->out().find("\"imported\":1"), std::string::npos) << c2->out();
  EXPECT_EQ(QueryText(db, "SELECT digest FROM job_results"), "stored");
  EXPECT_EQ(SumFailures(db), 0);
  // The attempt that ran it stays on record, with its worker.
  EXPECT_EQ(QueryText(db, "SELECT worker FROM jobs"), "hand");
  EXPECT_EQ(QueryInt(db, "SELECT count(*) FROM job_attempts WHERE outcome = 'done' AND "
                         "worker = 'hand'"),
            1);
}

// The coordinator dies while a job runs, and stays down past the worker's liveness and through
// a long backoff: the job's result reaches the restarted coordinator (re-sent) and its lease
// is still there (grace), so the job neither runs again nor counts a failure.
TEST(LongJobs, ResultOfAJobFinishedWhileTheCoordinatorWasDownIsResent) {
  TempDir dir;
  const std::string spec = dir / "study.textproto";
  WriteText(spec, SmallStudy("resend", Sleep(1200), 1, "[EMPTY]"));  // 3 jobs in a chain
  const std::string db = dir / "study.db";
  std::string ep;
  auto c1 = StartCoordinator(dir, {spec, "--db", db}, "c1", &ep);
  ASSERT_FALSE(ep.empty()) << c1->err();
  Process w1(Concat({"worker", "--connect", ep, "--id", "w1", "--reconnect-max-ms", "1600"}, kFast),
             dir / "w1.out");
  ASSERT_TRUE(WorkerRunsItsFirstJob(db, w1));
  c1->Signal(SIGKILL);
  ASSERT_EQ(c1->Wait(), 128 + SIGKILL);
  // The job ends meanwhile; the worker drops connections and backs off (200 ms .. 1.6 s).
  ASSERT_TRUE(WaitFor([&] { return w1.err().find("reconnecting in 1600 ms") != std::string::npos; },
                      seconds(15)))
      << w1.err();
  auto c2 = StartCoordinator(dir, {spec, "--db", db, "--bind", ep}, "c2", nullptr);
  ASSERT_EQ(c2->Wait(seconds(30)), 0) << c2->err();
  const auto jobs = ReadJobs(db);
  EXPECT_EQ(CountState(jobs, "done"), 3);
  for (const auto& [key, j] : jobs) {
    EXPECT_EQ(j.attempts, 1) << j.stage << " ran again\n" << c2->err() << w1.err();
    EXPECT_EQ(j.failures, 0) << j.stage;
  }
  EXPECT_EQ(QueryInt(db, "SELECT count(*) FROM job_attempts WHERE outcome <> 'done'"), 0);
  EXPECT_EQ(w1.Wait(seconds(10)), 0) << w1.err();
}

// A worker holds a running and a queued job when the coordinator restarts: its heartbeats
// name both, so neither lease expires.
TEST(LongJobs, RestartKeepsEveryLeaseAWorkerHolds) {
  TempDir dir;
  const std::string spec = dir / "study.textproto";
  WriteText(spec, SmallStudy("allleases", Sleep(1500), 2, "[EMPTY]"));  // collect, 2 + 2
  const std::string db = dir / "study.db";
  std::string ep;
  auto c1 = StartCoordinator(dir, {spec, "--db", db, "--prefetch", "1"}, "c1", &ep);
  ASSERT_FALSE(ep.empty()) << c1->err();
  Process w1(Concat({"worker", "--connect", ep, "--id", "w1", "--reconnect-max-ms", "400"}, kFast),
             dir / "w1.out");
  // Both trainings on w1: one running, one queued.
  ASSERT_TRUE(WaitFor([&] {
    return QueryInt(db, "SELECT count(*) FROM jobs WHERE stage = 'train_policy' AND state = "
                        "'running'") == 2;
  }));
  // The file says "running" when the ASSIGNs are queued: a heartbeat's time lets them land.
  std::this_thread::sleep_for(milliseconds(200));
  c1->Signal(SIGKILL);
  ASSERT_EQ(c1->Wait(), 128 + SIGKILL);
  auto c2 = StartCoordinator(dir, {spec, "--db", db, "--bind", ep}, "c2", nullptr);
  ASSERT_EQ(c2->Wait(seconds(30)), 0) << c2->err();
  EXPECT_EQ(CountState(ReadJobs(db), "done"), 5);
  EXPECT_EQ(SumFailures(db), 0);
  EXPECT_EQ(QueryInt(db, "SELECT count(*) FROM job_attempts WHERE outcome = 'lost'"), 0);
}

// A worker runs a job the coordinator no longer holds (here: a new study file): the
// coordinator answers its heartbeat with a Revoke, the worker stops the doomed job at once.
TEST(LongJobs, UnknownLeaseIsRevokedAndTheWorkerStopsTheJob) {
  TempDir dir;
  const std::string spec = dir / "study.textproto";
  WriteText(spec, SmallStudy("revoke", Sleep(8000), 1, "[EMPTY]"));
  std::string ep;
  auto c1 = StartCoordinator(dir, {spec, "--db", dir / "a.db"}, "c1", &ep);
  ASSERT_FALSE(ep.empty()) << c1->err();
  Process w1(Concat({"worker", "--connect", ep, "--id", "w1", "--reconnect-max-ms", "400"}, kFast),
             dir / "w1.out");
  ASSERT_TRUE(WorkerRunsItsFirstJob(dir / "a.db", w1));
  c1->Signal(SIGKILL);
  ASSERT_EQ(c1->Wait(), 128 + SIGKILL);
  std::string ep2;
  auto c2 = StartCoordinator(dir, {spec, "--db", dir / "b.db", "--bind", ep}, "c2", &ep2);
  const auto t0 = Clock::now();  // c2 serves
  ASSERT_TRUE(WaitFor([&] { return CountState(ReadJobs(dir / "b.db"), "running") == 1; },
                      seconds(20)));
  // Well before the 8 s job would have ended.
  EXPECT_LT(Clock::now() - t0, seconds(5)) << w1.err();
  EXPECT_NE(w1.err().find("revoked"), std::string::npos) << w1.err();
}

TEST(LongJobs, StoppingLocalModeHandsJobsBackWithoutFailures) {
  TempDir dir;
  const std::string spec = dir / "study.textproto";
  WriteText(spec, SmallStudy("stoplocal", Sleep(4000), 2, "[EMPTY]"));
  const std::string db = dir / "study.db";
  Process local({"local", spec, "--workers", "2", "--db", db, "--no-progress", "--heartbeat-ms",
                 "200"},
                dir / "local.out");
  ASSERT_TRUE(WaitFor([&] { return CountState(ReadJobs(db), "running") >= 1; }));
  std::this_thread::sleep_for(milliseconds(300));
  local.Signal(SIGINT);
  EXPECT_EQ(local.Wait(seconds(20)), 3) << local.err();  // stopped, not failed
  const auto jobs = ReadJobs(db);
  EXPECT_EQ(CountState(jobs, "running"), 0) << "a stopped job stays 'running' in the file";
  EXPECT_GE(QueryInt(db, "SELECT count(*) FROM job_attempts WHERE outcome = 'preempted'"), 1);
  EXPECT_EQ(SumFailures(db), 0);
}

// The pids of processes whose command line holds `needle` (as one argument).
std::vector<pid_t> ProcessesWithArgument(const std::string& needle) {
  std::vector<pid_t> found;
  for (const auto& e : std::filesystem::directory_iterator("/proc")) {
    const std::string name = e.path().filename().string();
    if (name.empty() || !std::isdigit(static_cast<unsigned char>(name[0]))) continue;
    std::ifstream in(e.path() / "cmdline", std::ios::binary);
    std::string cmdline((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    size_t at = 0;
    while (at < cmdline.size()) {
      const size_t end = cmdline.find('\0', at);
      if (cmdline.substr(at, end - at) == needle) found.push_back(std::stoi(name));
      if (end == std::string::npos) break;
      at = end + 1;
    }
  }
  return found;
}

// kill -9 of `vabs local` leaves no worker behind: they stop with their parent.
TEST(LongJobs, KilledLocalModeLeavesNoWorkerBehind) {
  TempDir dir;
  const std::string spec = dir / "study.textproto";
  WriteText(spec, SmallStudy("orphans", Sleep(30000), 2, "[EMPTY]"));
  const std::string db = dir / "study.db";
  Process local({"local", spec, "--workers", "2", "--db", db, "--no-progress", "--heartbeat-ms",
                 "200"},
                dir / "local.out");
  ASSERT_TRUE(WaitFor([&] { return CountState(ReadJobs(db), "running") >= 1; }));
  const std::string parent = std::to_string(local.pid());
  ASSERT_EQ(ProcessesWithArgument(parent).size(), 2u) << "the two workers name their parent";
  const auto killed = std::chrono::steady_clock::now();
  local.Signal(SIGKILL);
  local.Wait(seconds(5));
  EXPECT_TRUE(WaitFor([&] { return ProcessesWithArgument(parent).empty(); }, seconds(15)))
      << ProcessesWithArgument(parent).size() << " workers outlived vabs local";
  // They hand their jobs back (to nobody: the linger bounds it) and exit within seconds.
  const double gone_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - killed).count();
  EXPECT_LT(gone_s, 8.0);
  RecordProperty("workers_gone_ms", static_cast<int>(gone_s * 1000));
}

// SIGTERM of `vabs coordinator` tells its workers to stop their jobs (a training keeps its
// checkpoint), records the attempts as interrupted, and exits 3 (stopped, resumable).
TEST(LongJobs, StoppedCoordinatorStopsTheJobsOfItsWorkers) {
  TempDir dir;
  const std::string spec = dir / "study.textproto";
  WriteText(spec, SmallStudy("stopcoord", Sleep(30000), 1, "[EMPTY]"));
  const std::string db = dir / "study.db";
  std::string ep;
  auto c1 = StartCoordinator(dir, {spec, "--db", db}, "c1", &ep);
  ASSERT_FALSE(ep.empty()) << c1->err();
  Process w1(Concat({"worker", "--connect", ep, "--id", "w1"}, kFast), dir / "w1.out");
  ASSERT_TRUE(WaitFor([&] { return CountState(ReadJobs(db), "running") == 1; }));
  c1->Signal(SIGTERM);
  EXPECT_EQ(c1->Wait(seconds(10)), 3) << c1->err();
  EXPECT_TRUE(WaitFor(
      [&] { return w1.err().find("the coordinator is stopping") != std::string::npos; },
      seconds(10)))
      << w1.err();
  EXPECT_EQ(CountState(ReadJobs(db), "running"), 0);
  EXPECT_EQ(QueryInt(db, "SELECT count(*) FROM job_attempts WHERE outcome = 'interrupted'"), 1);
  EXPECT_EQ(SumFailures(db), 0);
  w1.Signal(SIGTERM);
  EXPECT_EQ(w1.Wait(seconds(10)), 0) << w1.err();
}

TEST(LongJobs, SigtermDuringReconnectBackoffExitsCleanly) {
  TempDir dir;
  const std::string spec = dir / "study.textproto";
  WriteText(spec, SmallStudy("backoff", Sleep(20000), 1, "[EMPTY]"));
  std::string ep;
  auto c1 = StartCoordinator(dir, {spec, "--db", dir / "study.db"}, "c1", &ep);
  ASSERT_FALSE(ep.empty()) << c1->err();
  Process w1(Concat({"worker", "--connect", ep, "--id", "w1", "--reconnect-max-ms", "5000"}, kFast),
             dir / "w1.out");
  ASSERT_TRUE(WorkerRunsItsFirstJob(dir / "study.db", w1));
  c1->Signal(SIGKILL);
  ASSERT_EQ(c1->Wait(), 128 + SIGKILL);
  // 200, 400, 800, then a 1.6 s backoff with no socket: SIGTERM lands in it.
  ASSERT_TRUE(WaitFor([&] { return w1.err().find("reconnecting in 1600 ms") != std::string::npos; },
                      seconds(15)))
      << w1.err();
  std::this_thread::sleep_for(milliseconds(300));
  w1.Signal(SIGTERM);
  EXPECT_EQ(w1.Wait(seconds(10)), 0) << w1.err();
}

// ---- one message never stops a study ----------------------------------------------------------

TEST(LongJobs, OutOfBoundsFloodingAndForeignMessagesAreRefused) {
  TempDir dir;
  const std::string spec = dir / "study.textproto";
  WriteText(spec, SmallStudy("bounds", Sleep(50), 2, "[EMPTY]"));
  const std::string db = dir / "study.db";
  std::string ep;
  auto coordinator = StartCoordinator(dir, {spec, "--db", db, "--prefetch", "0", "--json"}, "c",
                                      &ep);
  ASSERT_FALSE(ep.empty()) << coordinator->err();
  // READY with absurd thread counts.
  for (int threads : {50000000, 2000000000, INT_MAX, 0, -5}) {
    FakeWorker evil(ep, "threads-" + std::to_string(threads));
    evil.SendReady(threads);
    EXPECT_FALSE(evil.Next(proto::Envelope::kAssign, milliseconds(300))) << threads;
  }
  // A RESULT from a peer that learned another worker's lease token is not accepted.
  FakeWorker holder(ep, "holder"), thief(ep, "thief");
  holder.SendReady();
  auto a = holder.Next(proto::Envelope::kAssign);
  ASSERT_TRUE(a) << coordinator->err();
  proto::JobResult forged;
  forged.set_ok(true);
  forged.set_digest("forged");
  thief.SendResult(a->assign(), forged);
  EXPECT_FALSE(thief.Next(proto::Envelope::kAck, milliseconds(500)));
  proto::JobResult real;
  real.set_ok(true);
  real.set_digest("real");
  holder.SendResult(a->assign(), real);
  ASSERT_TRUE(holder.Next(proto::Envelope::kAck));
  // Well-formed floods: heartbeats and READYs by the ten thousand.
  FakeWorker flood(ep, "flood");
  for (int i = 0; i < 10000; ++i) {
    if (i % 2)
      flood.SendHeartbeat({});
    else
      flood.SendReady();
  }
  EXPECT_TRUE(flood.Next(proto::Envelope::kReject, seconds(10)));
  // A real worker finishes the study meanwhile.
  Process good(Concat({"worker", "--connect", ep, "--id", "good"}, kFast), dir / "good.out");
  ASSERT_EQ(coordinator->Wait(seconds(30)), 0) << coordinator->err();
  EXPECT_EQ(CountState(ReadJobs(db), "done"), 5);
  EXPECT_EQ(QueryText(db, "SELECT digest FROM job_results WHERE worker = 'holder'"), "real");
  EXPECT_GE(QueryInt(db, "SELECT count FROM protocol_events WHERE kind = 'out_of_bounds'"), 5);
  EXPECT_GE(QueryInt(db, "SELECT count FROM protocol_events WHERE kind = 'rate_limited'"), 32);
  EXPECT_EQ(QueryInt(db, "SELECT count FROM protocol_events WHERE kind = 'result_from_non_holder'"),
            1);
  const auto summary = nlohmann::json::parse(coordinator->out(), nullptr, false);
  ASSERT_TRUE(summary.is_object()) << coordinator->out();
  EXPECT_LT(summary["peak_rss_mb"].get<double>(), 300) << "READY threads grew the coordinator";
}

// ---- no worker idles while another hoards -----------------------------------------------------

// Started times (ms since the epoch) and workers of the done attempts of a stage.
std::vector<std::pair<int64_t, std::string>> Starts(const std::string& db, const std::string& stage) {
  std::vector<std::pair<int64_t, std::string>> out;
  results::OpenOptions ro;
  ro.read_only = true;
  auto d = results::Db::Open(db, ro);
  if (!d.ok()) return out;
  auto q = (*d)->Prepare(
      "SELECT CAST((julianday(a.started_at) - 2440587.5) * 86400000 AS INTEGER), a.worker"
      " FROM job_attempts a JOIN jobs j ON j.id = a.job_id WHERE a.outcome = 'done' AND j.stage "
      "= '" +
      stage + "' ORDER BY 1");
  if (!q.ok()) return out;
  while (true) {
    auto row = q->Step();
    if (!row.ok() || !*row) break;
    out.emplace_back(q->ColumnInt(0), q->ColumnText(1));
  }
  return out;
}

TEST(LongJobs, TwoWorkersStartTwoLongJobsAtOnce) {
  TempDir dir;
  const std::string spec = dir / "study.textproto";
  WriteText(spec, SmallStudy("together", Sleep(1500), 2, "[EMPTY]"));
  const std::string db = dir / "study.db";
  Process local({"local", spec, "--workers", "2", "--db", db, "--no-progress"}, dir / "local.out");
  ASSERT_EQ(local.Wait(seconds(30)), 0) << local.err();
  const auto trains = Starts(db, "train_policy");
  ASSERT_EQ(trains.size(), 2u);
  EXPECT_NE(trains[0].second, trains[1].second) << "one worker ran both";
  EXPECT_LT(trains[1].first - trains[0].first, 700) << "the second waited for the first";
}

TEST(LongJobs, WorkerThatJoinsLateGetsAJobQueuedOnAnother) {
  TempDir dir;
  const std::string spec = dir / "study.textproto";
  WriteText(spec, SmallStudy("late", Sleep(8000), 2, "[EMPTY]"));
  const std::string db = dir / "study.db";
  std::string ep;
  auto coordinator = StartCoordinator(dir, {spec, "--db", db, "--prefetch", "1"}, "c", &ep);
  ASSERT_FALSE(ep.empty()) << coordinator->err();
  Process a(Concat({"worker", "--connect", ep, "--id", "a"}, kFast), dir / "a.out");
  // a holds both trainings (one queued) before b exists.
  ASSERT_TRUE(WaitFor([&] {
    return QueryInt(db, "SELECT count(*) FROM jobs WHERE stage = 'train_policy' AND state = "
                        "'running' AND worker = 'a'") == 2;
  }));
  Process b(Concat({"worker", "--connect", ep, "--id", "b"}, kFast), dir / "b.out");
  // b gets the queued one while a still runs its first (8 s).
  EXPECT_TRUE(WaitFor(
      [&] {
        return QueryInt(db, "SELECT count(DISTINCT worker) FROM jobs WHERE stage = "
                            "'train_policy' AND state = 'running'") == 2;
      },
      seconds(20)))
      << "a kept its queued job while b idled\n" << coordinator->err();
  EXPECT_EQ(QueryInt(db, "SELECT count(*) FROM job_attempts WHERE outcome = 'interrupted'"), 1);
  EXPECT_EQ(SumFailures(db), 0);
}

// ---- a late worker never waits forever --------------------------------------------------------

TEST(LongJobs, WorkerStartedAfterTheStudyEndedExitsZeroWithinTheLinger) {
  TempDir dir;
  const std::string db = dir / "study.db";
  std::string ep;
  std::vector<std::string> args = {"coordinator", "--noop-jobs", "3", "--db", db, "--bind", "tcp://127.0.0.1:*",
                                   "--endpoint-file", dir / "ep", "--heartbeat-ms", "200",
                                   "--linger", "30"};
  Process coordinator(args, dir / "c.out");
  ep = WaitForEndpoint(dir / "ep");
  ASSERT_FALSE(ep.empty()) << coordinator.err();
  Process first(Concat({"worker", "--connect", ep, "--id", "first"}, kFast), dir / "first.out");
  ASSERT_EQ(first.Wait(seconds(10)), 0) << first.err();
  ASSERT_EQ(QueryInt(db, "SELECT count(*) FROM studies WHERE finished_at IS NOT NULL"), 1);
  Process late(Concat({"worker", "--connect", ep, "--id", "late"}, kFast), dir / "late.out");
  EXPECT_EQ(late.Wait(seconds(25)), 0) << late.err();
  EXPECT_NE(late.err().find("the study is over"), std::string::npos) << late.err();
  coordinator.Signal(SIGTERM);  // ends the linger early
  EXPECT_EQ(coordinator.Wait(seconds(10)), 0);
}

TEST(LongJobs, WorkerPointedAtNothingGivesUpNamingTheEndpoint) {
  TempDir dir;
  const auto t0 = Clock::now();
  Process w({"worker", "--connect", "tcp://127.0.0.1:1", "--give-up-after", "1", "--heartbeat-ms",
             "200"},
            dir / "w.out");
  const int rc = w.Wait(seconds(10));
  EXPECT_NE(rc, 0);
  EXPECT_NE(rc, -1) << "still running";
  EXPECT_LT(Clock::now() - t0, seconds(9));  // 1 s, plus the process start under load
  EXPECT_NE(w.err().find("tcp://127.0.0.1:1"), std::string::npos) << w.err();
  EXPECT_NE(w.err().find("--give-up-after"), std::string::npos) << w.err();
}

TEST(LongJobs, DispatchBenchEndsEveryTime) {
  TempDir dir;
  for (int run = 0; run < 20; ++run) {
    Process bench({"bench", "dispatch", "--jobs", "200", "--workers", "2", "--parallel-jobs", "0"},
                  dir / ("bench" + std::to_string(run) + ".out"));
    const int rc = bench.Wait(seconds(60));
    ASSERT_EQ(rc, 0) << "run " << run << (rc == -1 ? " hung" : " failed") << ": " << bench.err();
    EXPECT_NE(bench.out().find("\"jobs_per_s\""), std::string::npos) << bench.out();
  }
}

// ---- smaller ----------------------------------------------------------------------------------

TEST(LongJobs, HungJobTimesOutAsFailed) {
  TempDir dir;
  const std::string spec = dir / "study.textproto";
  WriteText(spec, SmallStudy("hung", Sleep(30000), 1, "[EMPTY]") +
                      "retry { max_attempts: 1 max_job_s: 1 }\n");
  const std::string db = dir / "study.db";
  std::string ep;
  auto coordinator = StartCoordinator(dir, {spec, "--db", db}, "c", &ep);
  ASSERT_FALSE(ep.empty()) << coordinator->err();
  Process w1(Concat({"worker", "--connect", ep, "--id", "w1"}, kFast), dir / "w1.out");
  ASSERT_EQ(coordinator->Wait(seconds(15)), 1) << coordinator->err();
  EXPECT_NE(JobError(db, "collect_control").find("timed out after 1 s"), std::string::npos)
      << JobError(db, "collect_control");
  // The worker was told to stop the job, so it leaves with the study, not 30 s later.
  EXPECT_EQ(w1.Wait(seconds(5)), 0) << w1.err();
}

}  // namespace
}  // namespace vabs::testing
