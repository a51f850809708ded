// A worker speaking the real wire protocol from the test's thread, for coordinator tests that
// need to see (and shape) what the coordinator hands out: it records every ASSIGN in order and
// answers each at once with a RESULT made by a callback (ok, the job's seed echoed, a sleep
// job's wall_s as if it had slept), until SHUTDOWN.
#pragma once

#include <chrono>
#include <functional>
#include <string>
#include <vector>
#include <zmq.hpp>

#include "shared/proto/job.pb.h"
#include "shared/wire.h"

namespace vabs::coordinator::testing {

class TestWorker {
 public:
  // Fills the result of a job (key, ok and applied seed are set before it is called).
  using Answer = std::function<void(const proto::JobSpec&, proto::JobResult*)>;

  TestWorker(const std::string& endpoint, int threads, Answer answer = {})
      : socket_(context_, zmq::socket_type::dealer), answer_(std::move(answer)) {
    socket_.set(zmq::sockopt::linger, 0);
    socket_.connect(endpoint);
    proto::Envelope ready;
    ready.mutable_ready()->set_worker_id("test-worker");
    ready.mutable_ready()->set_threads(threads);
    ready.mutable_ready()->add_capabilities("noop");
    socket_.send(zmq::buffer(EncodeEnvelope(ready)), zmq::send_flags::none);
  }

  // Serves until SHUTDOWN or `timeout`; false on timeout.
  bool Serve(std::chrono::milliseconds timeout = std::chrono::seconds(20)) {
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    proto::Envelope hb;
    hb.mutable_heartbeat();
    while (std::chrono::steady_clock::now() < deadline) {
      zmq::message_t msg;
      if (!socket_.recv(msg, zmq::recv_flags::dontwait)) {
        socket_.send(zmq::buffer(EncodeEnvelope(hb)), zmq::send_flags::dontwait);
        zmq::pollitem_t item{socket_.handle(), 0, ZMQ_POLLIN, 0};
        zmq::poll(&item, 1, std::chrono::milliseconds(50));
        continue;
      }
      auto env = DecodeEnvelope(msg.to_string_view());
      if (!env.ok()) continue;
      if (env->has_shutdown()) return true;
      if (!env->has_assign()) continue;
      const proto::JobSpec& job = env->assign().job();
      assigned_.push_back(job);
      proto::Envelope reply;
      auto* r = reply.mutable_result();
      r->set_lease_token(env->assign().lease_token());
      r->mutable_result()->set_key(job.key());
      r->mutable_result()->set_ok(true);
      r->mutable_result()->set_applied_seed(job.seed());
      // Reports the time a sleep job would have taken, as a real worker measures it.
      if (job.kind() == proto::SLEEP) r->mutable_result()->set_wall_s(job.sleep().ms() / 1000.0);
      if (answer_) answer_(job, r->mutable_result());
      socket_.send(zmq::buffer(EncodeEnvelope(reply)), zmq::send_flags::none);
    }
    return false;
  }

  // Every job handed to this worker, in order.
  const std::vector<proto::JobSpec>& assigned() const { return assigned_; }

 private:
  zmq::context_t context_{1};
  zmq::socket_t socket_;
  Answer answer_;
  std::vector<proto::JobSpec> assigned_;
};

}  // namespace vabs::coordinator::testing
