// PROGRESS through a real coordinator: hand-written DEALER clients take leases and report. An
// update from the lease holder reaches the snapshot, job_progress and `vabs status`; NaN,
// out-of-range values and a lease the sender does not hold are refused and counted, leave the
// stored progress as it was, and the coordinator goes on to finish the study.
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <functional>
#include <limits>
#include <optional>
#include <thread>
#include <vector>
#include <zmq.hpp>

#include "coordinator/coordinator.h"
#include "coordinator/study_status.h"
#include "results/study_status.h"
#include "results/db.h"
#include "shared/job_key.h"
#include "shared/wire.h"

namespace vabs::coordinator {
namespace {

using Clock = std::chrono::steady_clock;
using std::chrono::milliseconds;

// A worker that does nothing but what the test says, on the real wire protocol; it answers
// nothing by itself except with heartbeats naming what it holds.
class Client {
 public:
  Client(const std::string& endpoint, std::string id)
      : socket_(context_, zmq::socket_type::dealer), id_(std::move(id)) {
    socket_.set(zmq::sockopt::linger, 0);
    socket_.connect(endpoint);
    proto::Envelope ready;
    ready.mutable_ready()->set_worker_id(id_);
    ready.mutable_ready()->set_threads(1);
    ready.mutable_ready()->add_capabilities("sleep");
    Send(ready);
  }

  void Send(const proto::Envelope& env) {
    socket_.send(zmq::buffer(EncodeEnvelope(env)), zmq::send_flags::none);
  }

  void SendProgress(const std::string& lease, int64_t step, int64_t total, double loss,
                    double samples_per_s, double eta_s) {
    proto::Envelope env;
    auto* p = env.mutable_progress();
    p->set_lease_token(lease);
    p->set_step(step);
    p->set_total_steps(total);
    p->set_loss(loss);
    p->set_samples_per_s(samples_per_s);
    p->set_eta_s(eta_s);
    Send(env);
  }

  // A RESULT for the held lease, with the job's last progress if given (as a worker sends it).
  void SendResult(std::optional<proto::Progress> last = std::nullopt) {
    SendResultOf(*assign_, last);
  }
  void SendResultOf(const proto::Assign& assign,
                    std::optional<proto::Progress> last = std::nullopt) {
    proto::Envelope env;
    auto* r = env.mutable_result();
    if (last) *r->mutable_progress() = *last;
    r->set_lease_token(assign.lease_token());
    r->set_worker_id(id_);
    r->mutable_result()->set_key(assign.job().key());
    r->mutable_result()->set_ok(true);
    r->mutable_result()->set_applied_seed(assign.job().seed());
    r->mutable_result()->set_wall_s(0.1);
    Send(env);
  }

  // Reads what arrived and heartbeats every 100 ms.
  void Pump() {
    zmq::message_t msg;
    while (socket_.recv(msg, zmq::recv_flags::dontwait)) {
      auto env = DecodeEnvelope(msg.to_string_view());
      if (env.ok() && env->has_assign()) {
        assign_ = env->assign();
        assigns_.push_back(env->assign());
      }
      if (env.ok() && env->has_shutdown()) shutdown_ = true;
    }
    if (Clock::now() - last_heartbeat_ > milliseconds(100)) {
      proto::Envelope hb;
      hb.mutable_heartbeat()->set_worker_id(id_);
      if (assign_) hb.mutable_heartbeat()->add_lease_tokens(assign_->lease_token());
      Send(hb);
      last_heartbeat_ = Clock::now();
    }
  }

  const std::optional<proto::Assign>& assign() const { return assign_; }
  const std::vector<proto::Assign>& assigns() const { return assigns_; }  // in arrival order
  std::string lease() const { return assign_ ? assign_->lease_token() : ""; }
  bool shutdown() const { return shutdown_; }

 private:
  zmq::context_t context_{1};
  zmq::socket_t socket_;
  std::string id_;
  std::optional<proto::Assign> assign_;
  std::vector<proto::Assign> assigns_;
  bool shutdown_ = false;
  Clock::time_point last_heartbeat_{};
};

proto::JobSpec TrainJob(uint64_t seed, const std::string& variant) {
  proto::JobSpec job;
  job.set_kind(proto::SLEEP);
  job.mutable_sleep()->set_ms(1);
  job.set_seed(seed);
  job.mutable_labels()->set_stage("train_policy");
  job.mutable_labels()->set_variant(variant);
  job.mutable_labels()->set_training_seed(seed);
  job.mutable_labels()->set_has_training_seed(true);
  FinalizeJobSpec(&job);
  return job;
}

std::string TempDir() {
  const char* tmp = std::getenv("TMPDIR");
  std::string pattern = std::string(tmp && *tmp ? tmp : "/tmp") + "/vabs_progress_XXXXXX";
  VABS_CHECK(mkdtemp(pattern.data()) != nullptr);
  return pattern;
}

struct Row {
  int64_t step = -1, total_steps = -1, attempt = -1;
  double loss = 0, samples_per_s = 0, eta_s = 0;
  std::string worker;
};

// The job_progress row of `key` as another process reads it (read-only, WAL).
std::optional<Row> ReadRow(const std::string& db_path, const std::string& key) {
  results::OpenOptions ro;
  ro.read_only = true;
  auto db = results::Db::Open(db_path, ro);
  if (!db.ok()) return std::nullopt;
  auto q = (*db)->Prepare(
      "SELECT step, total_steps, loss, samples_per_s, eta_s, attempt, worker FROM job_progress"
      " WHERE job_key = ?1");
  if (!q.ok()) return std::nullopt;
  q->Bind(1, key);
  auto row = q->Step();
  if (!row.ok() || !*row) return std::nullopt;
  return Row{q->ColumnInt(0),    q->ColumnInt(1),    q->ColumnInt(5), q->ColumnDouble(2),
             q->ColumnDouble(3), q->ColumnDouble(4), q->ColumnText(6)};
}

const RunningJob* FindRunning(const Snapshot& s, const std::string& key) {
  for (const auto& r : s.running) {
    if (r.key == key) return &r;
  }
  return nullptr;
}

TEST(Progress, CompletionRateFallsBackToTheRunWhenTheWindowIsQuiet) {
  EXPECT_DOUBLE_EQ(CompletionRate(10, 5.0, 100, 60.0), 2.0);   // the last few seconds
  // Long jobs: none finished in the window, 17 in the 10 minutes of this run.
  EXPECT_DOUBLE_EQ(CompletionRate(0, 5.0, 17, 600.0), 17.0 / 600.0);
  EXPECT_DOUBLE_EQ(CompletionRate(0, 5.0, 0, 600.0), 0.0);    // nothing finished yet: unknown
  EXPECT_DOUBLE_EQ(CompletionRate(3, 0.1, 0, 0.1), 0.0);      // too short to say
}

// One story in order, over one coordinator and two clients: an update reaches the snapshot,
// the file and `vabs status`; six bad ones are refused and change nothing; the results carry
// the last update. Each phase checks the state the one before left, so it stays one test
// (about 160 lines) rather than six that would each replay the phases before them.
TEST(Progress, HolderUpdatesAreKeptAndBadOnesRefusedWhileTheStudyGoesOn) {
  const std::string dir = TempDir();
  StudyInput study;
  study.name = "progress";
  study.seed = 1;
  study.spec_text = "progress test";
  study.jobs = {TrainJob(1, "priv6"), TrainJob(2, "std6")};
  CoordinatorOptions options;
  options.db_path = dir + "/progress.db";
  options.prefetch = 0;  // one lease per client
  options.heartbeat_interval = milliseconds(200);
  options.tick_interval = milliseconds(20);
  std::atomic<bool> stop{false};
  options.stop = &stop;
  auto created = Coordinator::Create(options, std::move(study));
  ASSERT_TRUE(created.ok()) << created.status().ToString();
  Coordinator& coordinator = **created;
  Status run;
  std::thread serve([&] { run = coordinator.Run(); });
  struct Join {
    std::atomic<bool>& stop;
    std::thread& t;
    ~Join() {
      stop = true;
      if (t.joinable()) t.join();
    }
  } join{stop, serve};

  Client a(coordinator.endpoint(), "worker-a");
  Client b(coordinator.endpoint(), "worker-b");
  // Pumps both clients until `done` holds or 10 s pass.
  auto until = [&](const std::function<bool()>& done) {
    const auto deadline = Clock::now() + std::chrono::seconds(10);
    while (Clock::now() < deadline) {
      a.Pump();
      b.Pump();
      if (done()) return true;
      std::this_thread::sleep_for(milliseconds(5));
    }
    return false;
  };
  ASSERT_TRUE(until([&] { return a.assign() && b.assign(); }));
  const std::string key_a = a.assign()->job().key();
  const std::string key_b = b.assign()->job().key();

  // An update from the holder: in the snapshot at once, in the file with the next batch.
  a.SendProgress(a.lease(), 3, 10, 0.5, 100.0, 7.0);
  ASSERT_TRUE(until([&] {
    const RunningJob* r = FindRunning(coordinator.snapshot(), key_a);
    return r != nullptr && r->has_progress;
  }));
  {
    const Snapshot s = coordinator.snapshot();
    const RunningJob* r = FindRunning(s, key_a);
    ASSERT_NE(r, nullptr);
    EXPECT_EQ(r->stage, "train_policy");
    EXPECT_EQ(r->variant, a.assign()->job().labels().variant());
    EXPECT_EQ(r->training_seed, static_cast<int64_t>(a.assign()->job().seed()));
    EXPECT_EQ(r->worker, "worker-a");
    EXPECT_EQ(r->step, 3);
    EXPECT_EQ(r->total_steps, 10);
    EXPECT_DOUBLE_EQ(r->loss, 0.5);
    EXPECT_DOUBLE_EQ(r->samples_per_s, 100.0);
    EXPECT_DOUBLE_EQ(r->eta_s, 7.0);
    EXPECT_GE(r->age_s, 0.0);
    const RunningJob* other = FindRunning(s, key_b);
    ASSERT_NE(other, nullptr);
    EXPECT_FALSE(other->has_progress);
    EXPECT_EQ(s.protocol_errors, 0);
  }
  ASSERT_TRUE(until([&] { return ReadRow(options.db_path, key_a).has_value(); }));
  {
    const Row row = *ReadRow(options.db_path, key_a);
    EXPECT_EQ(row.step, 3);
    EXPECT_EQ(row.total_steps, 10);
    EXPECT_DOUBLE_EQ(row.loss, 0.5);
    EXPECT_DOUBLE_EQ(row.samples_per_s, 100.0);
    EXPECT_DOUBLE_EQ(row.eta_s, 7.0);
    EXPECT_EQ(row.attempt, 1);
    EXPECT_EQ(row.worker, "worker-a");
  }
  // `vabs status` reads it back from the file.
  {
    auto status = results::ReadStudyStatus(options.db_path);
    ASSERT_TRUE(status.ok()) << status.status().ToString();
    const auto& running = (*status)["studies"][0]["running"];
    ASSERT_EQ(running.size(), 2u) << running.dump();
    const auto& ra = running[0]["key"] == key_a ? running[0] : running[1];
    const auto& rb = running[0]["key"] == key_a ? running[1] : running[0];
    EXPECT_EQ(ra["step"], 3);
    EXPECT_EQ(ra["worker"], "worker-a");
    EXPECT_TRUE(rb["step"].is_null());
    const std::string seed = std::to_string(a.assign()->job().seed());
    EXPECT_EQ(FormatRunningJob(ra), "train_policy " + ra["variant"].get<std::string>() + " s" +
                                        seed + " 3/10 loss 0.5 100 samples/s ETA 7s");
    EXPECT_EQ(FormatRunningJob(rb).find("(no progress yet)") != std::string::npos, true);
    const std::string text = FormatStudyStatus(*status);
    EXPECT_NE(text.find("running " + key_a.substr(0, 12) + " on worker-a: train_policy"),
              std::string::npos)
        << text;
  }

  // Refused: NaN loss, a step past the total, negative samples/s, infinite ETA, a lease held
  // by another worker, and a lease nobody holds.
  const double nan = std::numeric_limits<double>::quiet_NaN();
  a.SendProgress(a.lease(), 4, 10, nan, 100.0, 6.0);
  a.SendProgress(a.lease(), 11, 10, 0.4, 100.0, 6.0);
  a.SendProgress(a.lease(), 5, 10, 0.4, -1.0, 6.0);
  a.SendProgress(a.lease(), 5, 10, 0.4, 100.0, std::numeric_limits<double>::infinity());
  b.SendProgress(a.lease(), 9, 10, 0.1, 100.0, 1.0);
  a.SendProgress("00000000deadbeef", 9, 10, 0.1, 100.0, 1.0);
  ASSERT_TRUE(until([&] { return coordinator.snapshot().protocol_errors >= 6; }))
      << coordinator.snapshot().protocol_errors;
  // A good update of the other job after them: once it is in the file, a batch went by.
  b.SendProgress(b.lease(), 2, 8, 1.5, 50.0, 12.0);
  ASSERT_TRUE(until([&] { return ReadRow(options.db_path, key_b).has_value(); }));
  {
    const Snapshot s = coordinator.snapshot();
    EXPECT_EQ(s.protocol_errors, 6);
    const RunningJob* r = FindRunning(s, key_a);
    ASSERT_NE(r, nullptr);
    EXPECT_EQ(r->step, 3);
    EXPECT_DOUBLE_EQ(r->loss, 0.5);
    EXPECT_DOUBLE_EQ(r->eta_s, 7.0);
    const Row row = *ReadRow(options.db_path, key_a);
    EXPECT_EQ(row.step, 3);
    EXPECT_DOUBLE_EQ(row.loss, 0.5);
    EXPECT_DOUBLE_EQ(row.samples_per_s, 100.0);
    EXPECT_EQ(ReadRow(options.db_path, key_b)->step, 2);
    EXPECT_EQ(ReadRow(options.db_path, key_b)->worker, "worker-b");
  }

  // The coordinator still serves. A result carries its job's last update (one no heartbeat
  // took), which lands with the result's commit; a bad one is refused, the result kept.
  proto::Progress ended;
  ended.set_step(10);
  ended.set_total_steps(10);
  ended.set_loss(0.25);
  ended.set_samples_per_s(120.0);
  a.SendResult(ended);
  proto::Progress bad = ended;
  bad.set_loss(nan);
  b.SendResult(bad);
  ASSERT_TRUE(until([&] { return a.shutdown() && b.shutdown(); }));
  serve.join();
  EXPECT_TRUE(run.ok()) << run.ToString();
  EXPECT_EQ(coordinator.snapshot().jobs.done, 2);
  EXPECT_TRUE(coordinator.snapshot().running.empty());
  const Row last = *ReadRow(options.db_path, key_a);
  EXPECT_EQ(last.step, 10);
  EXPECT_EQ(last.total_steps, 10);
  EXPECT_DOUBLE_EQ(last.samples_per_s, 120.0);
  EXPECT_EQ(ReadRow(options.db_path, key_b)->step, 2);
  created->reset();
  auto status = results::ReadStudyStatus(options.db_path);
  ASSERT_TRUE(status.ok());
  EXPECT_TRUE((*status)["studies"][0]["running"].empty());
  const auto& events = (*status)["protocol_events"];
  EXPECT_EQ(events.value("bad_progress", 0), 5) << events.dump();
  EXPECT_EQ(events.value("progress_from_non_holder", 0), 1) << events.dump();
  EXPECT_EQ(events.value("stale_progress", 0), 1) << events.dump();
  std::filesystem::remove_all(dir);
}

// With prefetch a worker holds a second lease queued behind its running job: `vabs status`
// shows it queued on that worker, not running, until the running job's result frees the
// worker; then it runs. Each attempt's record says when it began to run.
TEST(Progress, StatusShowsAPrefetchedJobQueuedUntilItsWorkerStartsIt) {
  const std::string dir = TempDir();
  StudyInput study;
  study.name = "prefetch";
  study.seed = 1;
  study.spec_text = "prefetch test";
  study.jobs = {TrainJob(1, "priv6"), TrainJob(2, "std6")};
  CoordinatorOptions options;
  options.db_path = dir + "/prefetch.db";
  options.prefetch = 1;
  options.heartbeat_interval = milliseconds(200);
  options.tick_interval = milliseconds(20);
  std::atomic<bool> stop{false};
  options.stop = &stop;
  auto created = Coordinator::Create(options, std::move(study));
  ASSERT_TRUE(created.ok()) << created.status().ToString();
  Coordinator& coordinator = **created;
  Status run;
  std::thread serve([&] { run = coordinator.Run(); });
  struct Join {
    std::atomic<bool>& stop;
    std::thread& t;
    ~Join() {
      stop = true;
      if (t.joinable()) t.join();
    }
  } join{stop, serve};

  Client a(coordinator.endpoint(), "worker-a");
  auto until = [&](const std::function<bool()>& done) {
    const auto deadline = Clock::now() + std::chrono::seconds(10);
    while (Clock::now() < deadline) {
      a.Pump();
      if (done()) return true;
      std::this_thread::sleep_for(milliseconds(5));
    }
    return false;
  };
  // The status from the file once both leases are there and the first one's start is in.
  auto status_text = [&](const std::function<bool(const nlohmann::json&)>& ready) {
    std::string text;
    until([&] {
      auto status = results::ReadStudyStatus(options.db_path);
      if (!status.ok()) return false;
      const auto& running = (*status)["studies"][0]["running"];
      if (!ready(running)) return false;
      text = FormatStudyStatus(*status);
      return true;
    });
    return text;
  };
  ASSERT_TRUE(until([&] { return a.assigns().size() == 2; }));
  const proto::Assign first = a.assigns()[0], second = a.assigns()[1];
  const std::string k1 = first.job().key().substr(0, 12), k2 = second.job().key().substr(0, 12);
  std::string text = status_text([](const nlohmann::json& running) {
    return running.size() == 2 && (running[0]["started"] != running[1]["started"]);
  });
  EXPECT_NE(text.find("running " + k1 + " on worker-a: "), std::string::npos) << text;
  EXPECT_NE(text.find("(no progress yet)"), std::string::npos) << text;
  EXPECT_NE(text.find("queued  " + k2 + " on worker-a: "), std::string::npos) << text;
  EXPECT_NE(text.find("(queued on its worker, not started)"), std::string::npos) << text;
  EXPECT_EQ(text.find("running " + k2), std::string::npos) << text;

  // The first job's result frees the worker: the queued one runs now.
  a.SendResultOf(first);
  text = status_text([](const nlohmann::json& running) {
    return running.size() == 1 && running[0]["started"] == true;
  });
  EXPECT_NE(text.find("running " + k2 + " on worker-a: "), std::string::npos) << text;
  EXPECT_EQ(text.find("queued  "), std::string::npos) << text;
  a.SendResultOf(second);
  ASSERT_TRUE(until([&] { return a.shutdown(); }));
  serve.join();
  EXPECT_TRUE(run.ok()) << run.ToString();
  created->reset();
  auto db = results::Db::Open(options.db_path, {.read_only = true});
  ASSERT_TRUE(db.ok());
  EXPECT_EQ(*(*db)->QueryInt("SELECT count(*) FROM job_attempts WHERE run_started_at IS NOT NULL"
                             " AND wall_s = 0.1"),
            2);
  EXPECT_EQ(*(*db)->QueryInt("SELECT count(*) FROM jobs WHERE wall_s = 0.1"), 2);
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace vabs::coordinator
