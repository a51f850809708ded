// End-to-end tests of the orchestrator with real processes on loopback (ephemeral ports):
// a worker killed mid-job, a coordinator killed mid-study, hostile frames, bad specs,
// preemption, crash jobs and reuse through the artifact store.
#include <gtest/gtest.h>

#include <map>
#include <set>
#include <zmq.hpp>

#include "results/db.h"
#include "shared/wire.h"
#include "tests/e2e/process.h"
#include "tests/e2e/study_db.h"

namespace vabs::testing {
namespace {

// Runs a study without faults, as the runs it is compared with run (a coordinator without an
// artifact store and two workers: a stored result also lists its artifacts, so its digest
// differs); returns key -> digest.
std::map<std::string, std::string> ReferenceDigests(const TempDir& dir, const std::string& spec) {
  Process coordinator(Concat({"coordinator", spec, "--db", dir / "reference.db", "--bind",
                              "tcp://127.0.0.1:*", "--endpoint-file", dir / "reference.ep"},
                             kFastCoordinator),
                      dir / "reference.out");
  const std::string ep = WaitForEndpoint(dir / "reference.ep");
  EXPECT_FALSE(ep.empty()) << coordinator.err();
  Process w1(Concat({"worker", "--connect", ep, "--id", "r1"}, kFast), dir / "r1.out");
  Process w2(Concat({"worker", "--connect", ep, "--id", "r2"}, kFast), dir / "r2.out");
  EXPECT_EQ(coordinator.Wait(), 0) << coordinator.err();
  w1.Wait();
  w2.Wait();
  std::map<std::string, std::string> out;
  for (const auto& [key, row] : ReadJobs(dir / "reference.db")) out[key] = row.digest;
  return out;
}

TEST(Orchestrator, WorkerKilledMidJobIsRequeuedAndTheStudyCompletes) {
  TempDir dir;
  const std::string spec = dir / "study.textproto";
  WriteText(spec, SmallStudy("killworker", "synthetic { kind: SLEEP sleep_ms: 400 }"));
  const auto reference = ReferenceDigests(dir, spec);
  ASSERT_EQ(reference.size(), 7u);

  const std::string db = dir / "study.db";
  Process coordinator(Concat({"coordinator", spec, "--db", db, "--bind", "tcp://127.0.0.1:*",
                              "--endpoint-file", dir / "ep", "--prefetch", "0"},
                             kFastCoordinator),
                      dir / "coordinator.out");
  const std::string ep = WaitForEndpoint(dir / "ep");
  ASSERT_FALSE(ep.empty()) << coordinator.err();
  Process w1(Concat({"worker", "--connect", ep, "--id", "w1"}, kFast), dir / "w1.out");
  Process w2(Concat({"worker", "--connect", ep, "--id", "w2"}, kFast), dir / "w2.out");

  // Kill whichever worker runs a sleep job first, in the middle of it.
  std::string victim;
  ASSERT_TRUE(WaitFor([&] {
    for (const auto& [key, j] : ReadJobs(db)) {
      if (j.state == "running" && !j.worker.empty()) victim = j.worker;
    }
    return !victim.empty();
  }));
  std::this_thread::sleep_for(std::chrono::milliseconds(100));
  (victim == "w1" ? w1 : w2).Signal(SIGKILL);

  ASSERT_EQ(coordinator.Wait(), 0) << coordinator.err();
  const auto jobs = ReadJobs(db);
  ASSERT_EQ(jobs.size(), reference.size());
  EXPECT_EQ(CountState(jobs, "done"), 7);
  int retried = 0;
  for (const auto& [key, j] : jobs) {
    EXPECT_EQ(j.digest, reference.at(key)) << "job " << key << " differs from the fault-free run";
    retried += j.attempts > 1;
  }
  EXPECT_GE(retried, 1);
  EXPECT_GE(QueryInt(db, "SELECT count(*) FROM job_attempts WHERE outcome = 'lost'"), 1);
}

TEST(Orchestrator, CoordinatorKilledMidStudyResumesWithoutRerunningFinishedJobs) {
  TempDir dir;
  const std::string spec = dir / "study.textproto";
  // 1 + 3 train_policy + 9 evaluate = 13 jobs of 150 ms.
  WriteText(spec, SmallStudy("killcoord", "synthetic { kind: SLEEP sleep_ms: 150 }", 3,
                             "[EMPTY, REGULAR, DENSE]"));
  const auto reference = ReferenceDigests(dir, spec);
  ASSERT_EQ(reference.size(), 13u);

  const std::string db = dir / "study.db";
  auto coordinator =
      std::make_unique<Process>(Concat({"coordinator", spec, "--db", db, "--bind",
                                        "tcp://127.0.0.1:*", "--endpoint-file", dir / "ep"},
                                       kFastCoordinator),
                                dir / "c1.out");
  const std::string ep = WaitForEndpoint(dir / "ep");
  ASSERT_FALSE(ep.empty());
  Process w1(Concat({"worker", "--connect", ep, "--id", "w1", "--reconnect-max-ms", "400"}, kFast),
             dir / "w1.out");
  Process w2(Concat({"worker", "--connect", ep, "--id", "w2", "--reconnect-max-ms", "400"}, kFast),
             dir / "w2.out");
  ASSERT_TRUE(WaitFor([&] { return CountState(ReadJobs(db), "done") >= 4; }));
  coordinator->Signal(SIGKILL);
  ASSERT_EQ(coordinator->Wait(), 128 + SIGKILL);
  const auto before = ReadJobs(db);
  const int done_before = CountState(before, "done");
  ASSERT_LT(done_before, 13);

  // Same file, same address: the workers reconnect on their own.
  coordinator = std::make_unique<Process>(
      Concat({"coordinator", spec, "--db", db, "--bind", ep}, kFastCoordinator), dir / "c2.out");
  ASSERT_EQ(coordinator->Wait(), 0) << coordinator->err();
  const auto after = ReadJobs(db);
  EXPECT_EQ(CountState(after, "done"), 13);
  for (const auto& [key, j] : before) {
    if (j.state != "done") continue;
    EXPECT_EQ(after.at(key).attempts, j.attempts) << "finished job " << key << " ran again";
    EXPECT_EQ(after.at(key).digest, j.digest);
  }
  for (const auto& [key, j] : after) EXPECT_EQ(j.digest, reference.at(key));
  EXPECT_EQ(QueryInt(db, "SELECT count(*) FROM job_results"), 13);
  EXPECT_EQ(QueryInt(db, "SELECT count(*) FROM job_attempts WHERE outcome = 'done'"), 13);
  EXPECT_EQ(w1.Wait(std::chrono::seconds(10)), 0);
  EXPECT_EQ(w2.Wait(std::chrono::seconds(10)), 0);
}

TEST(Orchestrator, GarbageAndWrongVersionFramesDoNotStopTheStudy) {
  TempDir dir;
  const std::string spec = dir / "study.textproto";
  WriteText(spec, SmallStudy("garbage", "synthetic { kind: SLEEP sleep_ms: 100 }"));
  const std::string db = dir / "study.db";
  Process coordinator(Concat({"coordinator", spec, "--db", db, "--bind", "tcp://127.0.0.1:*",
                              "--endpoint-file", dir / "ep"},
                             kFastCoordinator),
                      dir / "coordinator.out");
  const std::string ep = WaitForEndpoint(dir / "ep");
  Process w1(Concat({"worker", "--connect", ep}, kFast), dir / "w1.out");

  zmq::context_t context;
  zmq::socket_t evil(context, zmq::socket_type::dealer);
  evil.set(zmq::sockopt::linger, 0);
  evil.connect(ep);
  evil.send(zmq::str_buffer("\x01\x02garbage"), zmq::send_flags::none);
  proto::Envelope ready;
  ready.mutable_ready()->set_worker_id("evil");
  const std::string good = EncodeEnvelope(ready);
  evil.send(zmq::buffer(good.substr(0, good.size() - 3)), zmq::send_flags::none);  // truncated
  proto::Envelope empty;
  empty.set_protocol_version(kProtocolVersion);
  evil.send(zmq::buffer(EncodeEnvelope(empty)), zmq::send_flags::none);  // unknown type
  evil.send(zmq::str_buffer("VABS"), zmq::send_flags::sndmore);          // two frames
  evil.send(zmq::str_buffer("more"), zmq::send_flags::none);
  proto::Envelope old = ready;
  old.set_protocol_version(kProtocolVersion + 41);
  evil.send(zmq::buffer(EncodeEnvelope(old)), zmq::send_flags::none);  // wrong version
  proto::Envelope stale;
  stale.mutable_result()->set_lease_token("not-a-lease");
  evil.send(zmq::buffer(EncodeEnvelope(stale)), zmq::send_flags::none);  // stale result

  // The wrong-version READY is answered with a Reject.
  zmq::pollitem_t items[] = {{evil.handle(), 0, ZMQ_POLLIN, 0}};
  bool rejected = false;
  for (int i = 0; i < 50 && !rejected; ++i) {
    zmq::poll(items, 1, std::chrono::milliseconds(100));
    zmq::message_t msg;
    while (evil.recv(msg, zmq::recv_flags::dontwait)) {
      auto env = DecodeEnvelope(msg.to_string_view());
      if (env.ok() && env->has_reject()) rejected = true;
    }
  }
  EXPECT_TRUE(rejected);

  ASSERT_EQ(coordinator.Wait(), 0) << coordinator.err();
  EXPECT_EQ(CountState(ReadJobs(db), "done"), 7);
  for (const char* kind : {"truncated_or_garbage", "unknown_message_type", "bad_framing",
                           "wrong_protocol_version", "stale_result"}) {
    EXPECT_GE(
        QueryInt(db, std::string("SELECT count FROM protocol_events WHERE kind = '") + kind + "'"),
        1)
        << kind;
  }
}

TEST(Orchestrator, BadSpecExitsTwoNamingFileLineAndFieldWithoutWritingADatabase) {
  TempDir dir;
  struct Case {
    std::string text, expect;
  };
  const std::vector<Case> cases = {
      {SmallStudy("bad", "synthetic { kind: NOOP }") + "seeds_: 3\n", "seeds_"},
      {SmallStudy("bad", "synthetic { kind: NOOP }") + "variant { name: \"rgb\" rgb {} }\n",
       "variant[1].name"},
      {SmallStudy("bad", "synthetic { kind: NOOP }", 2, "[EMPTY, EMPTY]"), "densities[1]"},
      {SmallStudy("bad", "synthetic { kind: NOOP }") + "retry { max_attempts: 500 }\n",
       "retry.max_attempts"},
  };
  for (size_t i = 0; i < cases.size(); ++i) {
    const std::string spec = dir / ("bad" + std::to_string(i) + ".textproto");
    const std::string db = dir / ("bad" + std::to_string(i) + ".db");
    WriteText(spec, cases[i].text);
    Process local({"local", spec, "--db", db, "--no-progress"}, dir / ("bad" + std::to_string(i)));
    EXPECT_EQ(local.Wait(), 2) << cases[i].text;
    const std::string err = local.err();
    EXPECT_NE(err.find(spec), std::string::npos) << err;
    EXPECT_NE(err.find(cases[i].expect), std::string::npos) << err;
    if (i < 3) {
      EXPECT_NE(err.find(spec + ":"), std::string::npos) << "no line number: " << err;
    }
    EXPECT_FALSE(std::filesystem::exists(db)) << "a bad spec wrote " << db;
  }
  // The validation error points at the duplicate's line (the last line of the spec).
  const std::string err = Slurp(dir / "bad1.err");
  EXPECT_NE(err.find("bad1.textproto:10:"), std::string::npos) << err;
}

TEST(Orchestrator, SigtermHandsTheJobBackWithoutCountingAFailure) {
  TempDir dir;
  const std::string spec = dir / "study.textproto";
  WriteText(spec, SmallStudy("sigterm", "synthetic { kind: SLEEP sleep_ms: 500 }", 1, "[EMPTY]"));
  const std::string db = dir / "study.db";
  Process coordinator(Concat({"coordinator", spec, "--db", db, "--bind", "tcp://127.0.0.1:*",
                              "--endpoint-file", dir / "ep"},
                             kFastCoordinator),
                      dir / "coordinator.out");
  const std::string ep = WaitForEndpoint(dir / "ep");
  auto w1 = std::make_unique<Process>(Concat({"worker", "--connect", ep, "--id", "w1"}, kFast),
                                      dir / "w1.out");
  ASSERT_TRUE(WaitFor([&] { return CountState(ReadJobs(db), "running") == 1; }));
  w1->Signal(SIGTERM);
  EXPECT_EQ(w1->Wait(std::chrono::seconds(10)), 0) << w1->err();
  Process w2(Concat({"worker", "--connect", ep, "--id", "w2"}, kFast), dir / "w2.out");
  ASSERT_EQ(coordinator.Wait(), 0) << coordinator.err();
  const auto jobs = ReadJobs(db);
  EXPECT_EQ(CountState(jobs, "done"), 3);
  int preempted = 0;
  for (const auto& [key, j] : jobs) {
    EXPECT_EQ(j.failures, 0);
    preempted += j.preemptions;
  }
  EXPECT_EQ(preempted, 1);
  // The cancelled job's RELEASE says why, and no worker row without an id appears.
  EXPECT_EQ(QueryInt(db, "SELECT count(*) FROM job_attempts WHERE error = 'preempted: SIGTERM'"),
            1);
  EXPECT_EQ(QueryInt(db, "SELECT count(*) FROM workers WHERE id = ''"), 0);
  EXPECT_EQ(QueryInt(db, "SELECT count(*) FROM workers WHERE id = 'w1' AND state = 'gone'"), 1);
}

// SIGTERM while the worker waits to reconnect (its coordinator went silent): it hands the job
// back on a fresh connection, which the coordinator must take as the lease holder's, so the job
// is requeued as a preemption, not lost later as a failure.
TEST(Orchestrator, SigtermDuringReconnectBackoffStillHandsTheJobBack) {
  TempDir dir;
  const std::string spec = dir / "study.textproto";
  WriteText(spec, SmallStudy("backoff", "synthetic { kind: SLEEP sleep_ms: 30000 }", 1, "[EMPTY]"));
  const std::string db = dir / "study.db";
  // A 10 s liveness: the test's pause of the coordinator must not cost the lease by itself.
  Process coordinator({"coordinator", spec, "--db", db, "--bind", "tcp://127.0.0.1:*",
                       "--endpoint-file", dir / "ep", "--heartbeat-ms", "200", "--liveness",
                       "50", "--linger", "0"},
                      dir / "coordinator.out");
  const std::string ep = WaitForEndpoint(dir / "ep");
  ASSERT_FALSE(ep.empty()) << coordinator.err();
  // Reconnects after 2 s of silence, then waits 1 s (its first backoff) before dialling again.
  Process w1({"worker", "--connect", ep, "--id", "w1", "--heartbeat-ms", "1000", "--liveness",
              "2"},
             dir / "w1.out");
  ASSERT_TRUE(WaitFor([&] { return CountState(ReadJobs(db), "running") == 1; }));
  coordinator.Signal(SIGSTOP);
  const bool backoff =
      WaitFor([&] { return w1.err().find("reconnecting in") != std::string::npos; },
              std::chrono::seconds(10));
  w1.Signal(SIGTERM);
  coordinator.Signal(SIGCONT);
  ASSERT_TRUE(backoff) << w1.err();
  EXPECT_EQ(w1.Wait(std::chrono::seconds(10)), 0) << w1.err();
  EXPECT_TRUE(WaitFor(
      [&] {
        return QueryInt(db, "SELECT count(*) FROM job_attempts WHERE outcome = 'preempted'") == 1;
      },
      std::chrono::seconds(5)))
      << w1.err() << coordinator.err();
  EXPECT_EQ(QueryInt(db, "SELECT count(*) FROM job_attempts WHERE outcome <> 'preempted'"), 0);
  EXPECT_EQ(QueryInt(db, "SELECT sum(failures) FROM jobs"), 0);
  EXPECT_TRUE(WaitFor([&] {
    return QueryInt(db, "SELECT count(*) FROM workers WHERE id = 'w1' AND state = 'gone'") == 1;
  }, std::chrono::seconds(5)));
  coordinator.Signal(SIGTERM);
  EXPECT_NE(coordinator.Wait(std::chrono::seconds(20)), -1);
}

// SIGTERM during a job that notices its cancel only seconds later (hash_chain checks between
// slices of some seconds each at 200 M iterations): the worker heartbeats while it waits, so the coordinator (600 ms
// liveness) keeps the lease until the RELEASE, and counts a preemption, not a lost worker.
TEST(Orchestrator, SigtermDuringAJobSlowToStopKeepsTheLeaseUntilTheRelease) {
  TempDir dir;
  const std::string spec = dir / "study.textproto";
  WriteText(spec, SmallStudy("slowstop", "synthetic { kind: HASH_CHAIN iterations: 200000000 }",
                             1, "[EMPTY]"));
  const std::string db = dir / "study.db";
  Process coordinator(Concat({"coordinator", spec, "--db", db, "--bind", "tcp://127.0.0.1:*",
                              "--endpoint-file", dir / "ep"},
                             kFastCoordinator),
                      dir / "coordinator.out");
  const std::string ep = WaitForEndpoint(dir / "ep");
  ASSERT_FALSE(ep.empty()) << coordinator.err();
  Process w1(Concat({"worker", "--connect", ep, "--id", "w1"}, kFast), dir / "w1.out");
  ASSERT_TRUE(WaitFor([&] { return CountState(ReadJobs(db), "running") == 1; }));
  std::this_thread::sleep_for(std::chrono::milliseconds(300));  // inside its first slice
  w1.Signal(SIGTERM);
  EXPECT_EQ(w1.Wait(std::chrono::seconds(30)), 0) << w1.err();
  EXPECT_TRUE(WaitFor(
      [&] {
        return QueryInt(db, "SELECT count(*) FROM job_attempts WHERE outcome = 'preempted'") == 1;
      },
      std::chrono::seconds(5)))
      << w1.err() << coordinator.err();
  EXPECT_EQ(QueryInt(db, "SELECT count(*) FROM job_attempts WHERE outcome <> 'preempted'"), 0)
      << coordinator.err();
  EXPECT_EQ(QueryInt(db, "SELECT sum(failures) FROM jobs"), 0);
  coordinator.Signal(SIGTERM);
  EXPECT_NE(coordinator.Wait(std::chrono::seconds(20)), -1);
}

TEST(Orchestrator, FailingStageIsRecordedAndBlocksItsDependents) {
  TempDir dir;
  const std::string spec = dir / "study.textproto";
  WriteText(spec,
            SmallStudy("failing", "synthetic { kind: NOOP fail_stages: [\"train_policy\"] }"));
  const std::string db = dir / "study.db";
  Process local({"local", spec, "--db", db, "--no-progress", "--json"}, dir / "local.out");
  EXPECT_EQ(local.Wait(), 1) << "a study with failed jobs exits 1";
  const auto jobs = ReadJobs(db);
  ASSERT_EQ(jobs.size(), 7u);
  for (const auto& [key, j] : jobs) {
    if (j.stage == "collect_control")
      EXPECT_EQ(j.state, "done");
    else
      EXPECT_EQ(j.state, "failed") << j.stage;
  }
  EXPECT_EQ(QueryInt(db, "SELECT count(*) FROM jobs WHERE error LIKE 'blocked: input %'"), 4);
  EXPECT_NE(local.out().find("\"failed\":6"), std::string::npos) << local.out();
}

TEST(Orchestrator, ArtifactStoreReusesFinishedKeysAcrossStudiesAndRerunsCorruptOnes) {
  TempDir dir;
  const std::string spec_a = dir / "a.textproto", spec_b = dir / "b.textproto";
  WriteText(spec_a, SmallStudy("first", "synthetic { kind: HASH_CHAIN iterations: 1000 }"));
  WriteText(spec_b, SmallStudy("second", "synthetic { kind: HASH_CHAIN iterations: 1000 }"));
  const std::string store = dir / "store";
  Process a({"local", spec_a, "--db", dir / "a.db", "--store", store, "--no-progress", "--json"},
            dir / "a.out");
  ASSERT_EQ(a.Wait(), 0) << a.err();
  EXPECT_NE(a.out().find("\"jobs_run\":7"), std::string::npos) << a.out();
  // Corrupt one stored result: that key runs again, the others are imported.
  const auto jobs = ReadJobs(dir / "a.db");
  std::string leaf;
  for (const auto& [key, j] : jobs)
    if (j.stage == "evaluate") leaf = key;
  WriteText(store + "/" + leaf + "/result.pb", "corrupt");
  Process b({"local", spec_b, "--db", dir / "b.db", "--store", store, "--no-progress", "--json"},
            dir / "b.out");
  ASSERT_EQ(b.Wait(), 0) << b.err();
  EXPECT_NE(b.out().find("\"imported\":6"), std::string::npos) << b.out();
  EXPECT_NE(b.out().find("\"jobs_run\":1"), std::string::npos) << b.out();
  for (const auto& [key, j] : ReadJobs(dir / "b.db")) EXPECT_EQ(j.digest, jobs.at(key).digest);
}

TEST(Orchestrator, SecondCoordinatorOnTheSameFileRefuses) {
  TempDir dir;
  const std::string spec = dir / "study.textproto";
  WriteText(spec, SmallStudy("twice", "synthetic { kind: SLEEP sleep_ms: 100 }"));
  const std::string db = dir / "study.db";
  Process first(Concat({"coordinator", spec, "--db", db, "--bind", "tcp://127.0.0.1:*",
                        "--endpoint-file", dir / "ep"},
                       kFastCoordinator),
                dir / "first.out");
  ASSERT_FALSE(WaitForEndpoint(dir / "ep").empty());
  Process second({"coordinator", spec, "--db", db, "--bind", "tcp://127.0.0.1:*"},
                 dir / "second.out");
  EXPECT_EQ(second.Wait(), 1);
  EXPECT_NE(second.err().find("another coordinator"), std::string::npos) << second.err();
}

}  // namespace
}  // namespace vabs::testing
