// The worker's exchange with a scripted coordinator: a real ROUTER socket on loopback in
// this process, RunWorker on a thread. What the worker sends is checked message by message.
#include "worker/worker.h"

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <map>
#include <optional>
#include <string>
#include <thread>
#include <zmq.hpp>

#include "shared/job_key.h"
#include "shared/proto/protocol.pb.h"
#include "shared/version.h"
#include "shared/wire.h"

namespace vabs::worker {
namespace {

using Clock = std::chrono::steady_clock;
using std::chrono::milliseconds;

// The coordinator's side of the conversation: one ROUTER socket, one worker.
class ScriptedCoordinator {
 public:
  ScriptedCoordinator() : router_(context_, zmq::socket_type::router) {
    router_.set(zmq::sockopt::linger, 0);
    router_.bind("tcp://127.0.0.1:*");
    endpoint_ = router_.get(zmq::sockopt::last_endpoint);
  }

  const std::string& endpoint() const { return endpoint_; }

  // The next message of the given body, skipping heartbeats (and anything else when
  // `skip_others`); nullopt after `timeout`.
  std::optional<proto::Envelope> Next(proto::Envelope::BodyCase body,
                                      milliseconds timeout = milliseconds(5000)) {
    const auto deadline = Clock::now() + timeout;
    while (Clock::now() < deadline) {
      zmq::pollitem_t item{router_.handle(), 0, ZMQ_POLLIN, 0};
      zmq::poll(&item, 1, milliseconds(20));
      if (!(item.revents & ZMQ_POLLIN)) continue;
      zmq::message_t identity, frame;
      (void)router_.recv(identity);
      (void)router_.recv(frame);
      identity_ = identity.to_string();
      auto env = DecodeEnvelope(frame.to_string_view());
      if (!env.ok()) continue;
      ++received_[env->body_case()];
      if (env->body_case() == body) return *env;
    }
    return std::nullopt;
  }

  int Received(proto::Envelope::BodyCase body) { return received_[body]; }

  void Send(const proto::Envelope& env) { SendRaw(EncodeEnvelope(env)); }
  void SendRaw(const std::string& bytes) {
    ASSERT_FALSE(identity_.empty()) << "no worker has spoken yet";
    router_.send(zmq::buffer(identity_), zmq::send_flags::sndmore);
    router_.send(zmq::buffer(bytes));
  }

  void Assign(const proto::JobSpec& job, const std::string& token) {
    proto::Envelope env;
    *env.mutable_assign()->mutable_job() = job;
    env.mutable_assign()->set_lease_token(token);
    env.mutable_assign()->set_attempt(1);
    Send(env);
  }
  void Ack(const std::string& token) {
    proto::Envelope env;
    env.mutable_ack()->set_lease_token(token);
    Send(env);
  }
  void Shutdown() {
    proto::Envelope env;
    env.mutable_shutdown()->set_reason("study over");
    Send(env);
  }

 private:
  zmq::context_t context_{1};
  zmq::socket_t router_;
  std::string endpoint_;
  std::string identity_;
  std::map<int, int> received_;
};

proto::JobSpec Noop(uint64_t seed) {
  proto::JobSpec spec;
  spec.set_kind(proto::NOOP);
  spec.set_seed(seed);
  FinalizeJobSpec(&spec);
  return spec;
}

proto::JobSpec Sleep(int ms) {
  proto::JobSpec spec;
  spec.set_kind(proto::SLEEP);
  spec.mutable_sleep()->set_ms(ms);
  FinalizeJobSpec(&spec);
  return spec;
}

// RunWorker on a thread, with fast heartbeats.
class WorkerThread {
 public:
  explicit WorkerThread(const std::string& endpoint, milliseconds give_up = milliseconds(0)) {
    options_.connect = endpoint;
    options_.worker_id = "w-test";
    options_.heartbeat_interval = milliseconds(50);
    options_.liveness = 3;
    options_.reconnect_min = milliseconds(50);
    options_.reconnect_max = milliseconds(200);
    options_.give_up_after = give_up;
    options_.terminate = &terminate_;
    thread_ = std::thread([this] { status_ = RunWorker(options_); });
  }
  ~WorkerThread() {
    terminate_ = true;
    if (thread_.joinable()) thread_.join();
  }
  void Terminate() { terminate_ = true; }
  // The worker's return, waiting at most `timeout`; nullopt if it still runs.
  std::optional<Status> Join(milliseconds timeout = milliseconds(5000)) {
    const auto deadline = Clock::now() + timeout;
    while (Clock::now() < deadline && !status_) std::this_thread::sleep_for(milliseconds(5));
    if (!status_) return std::nullopt;
    thread_.join();
    return *status_;
  }

 private:
  WorkerOptions options_;
  std::atomic<bool> terminate_{false};
  std::optional<Status> status_;
  std::thread thread_;
};

TEST(Worker, SaysReadyRunsWhatItIsAssignedAndStopsWhenTheStudyIsOver) {
  ScriptedCoordinator c;
  WorkerThread w(c.endpoint());
  auto ready = c.Next(proto::Envelope::kReady);
  ASSERT_TRUE(ready);
  EXPECT_EQ(ready->ready().worker_id(), "w-test");
  EXPECT_EQ(ready->ready().code_version(), CodeVersion());
  EXPECT_NE(std::find(ready->ready().capabilities().begin(), ready->ready().capabilities().end(),
                      "noop"),
            ready->ready().capabilities().end());
  const proto::JobSpec job = Noop(7);
  c.Assign(job, "lease-1");
  auto result = c.Next(proto::Envelope::kResult);
  ASSERT_TRUE(result);
  EXPECT_EQ(result->result().lease_token(), "lease-1");
  EXPECT_EQ(result->result().worker_id(), "w-test");
  EXPECT_EQ(result->result().result().key(), job.key());
  EXPECT_TRUE(result->result().result().ok());
  EXPECT_EQ(result->result().result().applied_seed(), 7u);
  c.Ack("lease-1");
  c.Shutdown();
  auto end = w.Join();
  ASSERT_TRUE(end) << "the worker did not stop on SHUTDOWN";
  EXPECT_TRUE(end->ok()) << end->ToString();
}

TEST(Worker, ResendsAResultUntilItIsAcknowledged) {
  ScriptedCoordinator c;
  WorkerThread w(c.endpoint());
  ASSERT_TRUE(c.Next(proto::Envelope::kReady));
  c.Assign(Noop(1), "lease-1");
  auto first = c.Next(proto::Envelope::kResult);
  ASSERT_TRUE(first);
  // Unanswered for a liveness window (3 × 50 ms): the same result again.
  auto again = c.Next(proto::Envelope::kResult, milliseconds(2000));
  ASSERT_TRUE(again) << "an unacknowledged result was not re-sent";
  EXPECT_EQ(again->result().lease_token(), "lease-1");
  EXPECT_EQ(again->result().result().digest(), first->result().result().digest());
  c.Ack("lease-1");
  // A re-send already on its way may cross the ACK, and on a loaded machine the worker may
  // have reconnected (three silent heartbeats) just before the ACK went to its old
  // connection: as a coordinator does, every copy that comes is acknowledged again. Once an
  // ACK has arrived, heartbeats go on and the result is not sent again (over more than three
  // liveness windows).
  for (int copies = 0; copies < 5 && c.Next(proto::Envelope::kResult, milliseconds(200));
       ++copies) {
    c.Ack("lease-1");
  }
  ASSERT_TRUE(c.Next(proto::Envelope::kHeartbeat));
  EXPECT_FALSE(c.Next(proto::Envelope::kResult, milliseconds(600)));
}

TEST(Worker, HeartbeatsNameTheRunningAndTheQueuedLeases) {
  ScriptedCoordinator c;
  WorkerThread w(c.endpoint());
  ASSERT_TRUE(c.Next(proto::Envelope::kReady));
  c.Assign(Sleep(60000), "running");
  c.Assign(Noop(2), "queued");
  std::optional<proto::Envelope> hb;
  const auto deadline = Clock::now() + milliseconds(3000);
  while (Clock::now() < deadline) {
    hb = c.Next(proto::Envelope::kHeartbeat);
    if (hb && hb->heartbeat().lease_tokens_size() == 2) break;
  }
  ASSERT_TRUE(hb);
  EXPECT_EQ(hb->heartbeat().lease_token(), "running");
  ASSERT_EQ(hb->heartbeat().lease_tokens_size(), 2);
  EXPECT_EQ(hb->heartbeat().lease_tokens(0), "running");
  EXPECT_EQ(hb->heartbeat().lease_tokens(1), "queued");
  EXPECT_EQ(hb->heartbeat().worker_id(), "w-test");
}

TEST(Worker, HandsItsJobsBackWhenTerminated) {
  ScriptedCoordinator c;
  WorkerThread w(c.endpoint());
  ASSERT_TRUE(c.Next(proto::Envelope::kReady));
  c.Assign(Sleep(60000), "long");
  ASSERT_TRUE(c.Next(proto::Envelope::kHeartbeat));  // it runs
  const auto t0 = Clock::now();
  w.Terminate();
  auto release = c.Next(proto::Envelope::kRelease);
  ASSERT_TRUE(release) << "no RELEASE after SIGTERM";
  EXPECT_EQ(release->release().lease_token(), "long");
  EXPECT_TRUE(release->release().leaving());
  auto end = w.Join();
  ASSERT_TRUE(end) << "the worker did not stop";
  EXPECT_TRUE(end->ok()) << end->ToString();
  EXPECT_LT(Clock::now() - t0, std::chrono::seconds(10)) << "the sleep job was not cancelled";
}

TEST(Worker, HandsBackAQueuedJobWhenItIsRevokedAndKeepsTheRunningOne) {
  ScriptedCoordinator c;
  WorkerThread w(c.endpoint());
  ASSERT_TRUE(c.Next(proto::Envelope::kReady));
  c.Assign(Sleep(60000), "running");
  c.Assign(Noop(3), "queued");
  ASSERT_TRUE(c.Next(proto::Envelope::kHeartbeat));
  proto::Envelope revoke;
  revoke.mutable_revoke()->add_lease_tokens("running");
  revoke.mutable_revoke()->add_lease_tokens("queued");
  revoke.mutable_revoke()->set_only_queued(true);
  revoke.mutable_revoke()->set_reason("an idle worker can start it");
  c.Send(revoke);
  auto release = c.Next(proto::Envelope::kRelease);
  ASSERT_TRUE(release);
  EXPECT_EQ(release->release().lease_token(), "queued");
  EXPECT_FALSE(release->release().leaving());
  // The running job stays: the next heartbeats name it alone.
  std::optional<proto::Envelope> hb;
  for (int i = 0; i < 3; ++i) hb = c.Next(proto::Envelope::kHeartbeat);
  ASSERT_TRUE(hb);
  ASSERT_EQ(hb->heartbeat().lease_tokens_size(), 1);
  EXPECT_EQ(hb->heartbeat().lease_tokens(0), "running");
  EXPECT_FALSE(c.Next(proto::Envelope::kResult, milliseconds(200)))
      << "the revoked queued job ran anyway";
}

TEST(Worker, IgnoresGarbageAndAWrongProtocolVersionFromTheCoordinator) {
  ScriptedCoordinator c;
  WorkerThread w(c.endpoint());
  ASSERT_TRUE(c.Next(proto::Envelope::kReady));
  c.SendRaw("\xff\x00 not a protobuf");
  c.SendRaw(std::string(100000, '\x07'));
  proto::Envelope future;
  future.set_protocol_version(kProtocolVersion + 1);
  future.mutable_shutdown()->set_reason("from a newer coordinator");
  c.SendRaw(future.SerializeAsString());
  const proto::JobSpec job = Noop(4);
  c.Assign(job, "after-garbage");
  auto result = c.Next(proto::Envelope::kResult);
  ASSERT_TRUE(result) << "the worker stopped serving after bad frames";
  EXPECT_EQ(result->result().result().key(), job.key());
  EXPECT_FALSE(w.Join(milliseconds(100))) << "a bad frame ended the worker";
}

TEST(Worker, StopsWhenTheCoordinatorRejectsIt) {
  ScriptedCoordinator c;
  WorkerThread w(c.endpoint());
  ASSERT_TRUE(c.Next(proto::Envelope::kReady));
  proto::Envelope reject;
  reject.mutable_reject()->set_reason("protocol version 1 is too old");
  c.Send(reject);
  auto end = w.Join();
  ASSERT_TRUE(end);
  EXPECT_EQ(end->code(), StatusCode::kFailedPrecondition);
  EXPECT_NE(end->message().find("protocol version 1 is too old"), std::string::npos)
      << end->ToString();
}

TEST(Worker, GivesUpNamingTheAddressWhenNoCoordinatorAnswers) {
  std::string endpoint;
  {
    ScriptedCoordinator gone;  // a port that was free a moment ago, closed again
    endpoint = gone.endpoint();
  }
  WorkerThread w(endpoint, milliseconds(400));
  auto end = w.Join(milliseconds(10000));
  ASSERT_TRUE(end) << "the worker did not give up";
  EXPECT_EQ(end->code(), StatusCode::kUnavailable);
  EXPECT_NE(end->message().find(endpoint), std::string::npos) << end->ToString();
  EXPECT_NE(end->message().find("--connect"), std::string::npos) << end->ToString();
}

}  // namespace
}  // namespace vabs::worker
