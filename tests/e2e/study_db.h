// Helpers of the end-to-end tests: read-only looks into a study file, small study specs,
// and a hand-written worker that speaks the wire protocol (docs/design.md) over a real socket.
#pragma once

#include <map>
#include <optional>
#include <string>
#include <vector>
#include <zmq.hpp>

#include "results/db.h"
#include "shared/version.h"
#include "shared/wire.h"
#include "tests/e2e/process.h"

namespace vabs::testing {

struct JobRow {
  std::string stage, state, worker, digest;
  int attempts = 0, failures = 0, preemptions = 0;
};

// key -> row, read through a read-only connection (the coordinator may be running or dead).
inline std::map<std::string, JobRow> ReadJobs(const std::string& db_path) {
  std::map<std::string, JobRow> out;
  results::OpenOptions ro;
  ro.read_only = true;
  auto db = results::Db::Open(db_path, ro);
  if (!db.ok()) return out;
  auto q = (*db)->Prepare(
      "SELECT j.key, j.stage, j.state, coalesce(j.worker, ''), coalesce(r.digest, ''),"
      " j.attempts, j.failures, j.preemptions FROM jobs j LEFT JOIN job_results r"
      " ON r.job_id = j.id");
  if (!q.ok()) return out;
  while (true) {
    auto row = q->Step();
    if (!row.ok() || !*row) break;
    JobRow r;
    r.stage = q->ColumnText(1);
    r.state = q->ColumnText(2);
    r.worker = q->ColumnText(3);
    r.digest = q->ColumnText(4);
    r.attempts = static_cast<int>(q->ColumnInt(5));
    r.failures = static_cast<int>(q->ColumnInt(6));
    r.preemptions = static_cast<int>(q->ColumnInt(7));
    out[q->ColumnText(0)] = r;
  }
  return out;
}

inline int64_t QueryInt(const std::string& db_path, const std::string& sql) {
  results::OpenOptions ro;
  ro.read_only = true;
  auto db = results::Db::Open(db_path, ro);
  if (!db.ok()) return -1;
  auto v = (*db)->QueryInt(sql);
  return v.ok() ? *v : -1;
}

inline int CountState(const std::map<std::string, JobRow>& jobs, const std::string& state) {
  int n = 0;
  for (const auto& [k, j] : jobs) n += j.state == state;
  return n;
}

// rgb only: collect_control, train_policy x seeds, evaluate x seeds x densities.
inline std::string SmallStudy(const std::string& name, const std::string& synthetic, int seeds = 2,
                       const std::string& densities = "[EMPTY, DENSE]") {
  std::string seed_list;
  for (int s = 1; s <= seeds; ++s) seed_list += (s > 1 ? ", " : "") + std::to_string(s);
  return "name: \"" + name +
         "\"\nseed: 7\n"
         "collect { town: \"Town01\" weathers: [1, 3] control_frames: 100 }\n"
         "evaluate { town: \"Town02\" weathers: [10, 14] routes: 5 repetitions: 1 }\n"
         "densities: " +
         densities + "\ntraining_seeds: [" + seed_list +
         "]\n"
         "policy { iterations: 10 batch: 4 }\n"
         "variant { name: \"rgb\" rgb {} }\n" +
         synthetic + "\n";
}

inline const std::vector<std::string> kFast = {"--heartbeat-ms", "200", "--liveness", "3"};

inline std::vector<std::string> Concat(std::vector<std::string> a, const std::vector<std::string>& b) {
  a.insert(a.end(), b.begin(), b.end());
  return a;
}

inline std::string QueryText(const std::string& db_path, const std::string& sql) {
  results::OpenOptions ro;
  ro.read_only = true;
  auto db = results::Db::Open(db_path, ro);
  if (!db.ok()) return "";
  auto q = (*db)->Prepare(sql);
  if (!q.ok()) return "";
  auto row = q->Step();
  if (!row.ok() || !*row) return "";
  return q->ColumnText(0);
}

// The coordinator flags of the tests: fast heartbeats, no linger (unless a test wants one).
inline const std::vector<std::string> kFastCoordinator = {"--heartbeat-ms", "200", "--liveness",
                                                          "3", "--linger", "0"};

// A worker written by hand: a DEALER socket that sends what a test tells it to.
class FakeWorker {
 public:
  FakeWorker(const std::string& endpoint, std::string id) : id_(std::move(id)) {
    socket_.set(zmq::sockopt::linger, 0);
    socket_.connect(endpoint);
  }
  const std::string& id() const { return id_; }

  void Send(const proto::Envelope& env) {
    socket_.send(zmq::buffer(EncodeEnvelope(env)), zmq::send_flags::none);
  }
  void SendReady(int threads = 1) {
    proto::Envelope env;
    env.mutable_ready()->set_worker_id(id_);
    env.mutable_ready()->add_capabilities("sleep");
    env.mutable_ready()->set_threads(threads);
    env.mutable_ready()->set_code_version(CodeVersion());
    Send(env);
  }
  void SendHeartbeat(const std::vector<std::string>& leases) {
    proto::Envelope env;
    env.mutable_heartbeat()->set_worker_id(id_);
    for (const auto& l : leases) env.mutable_heartbeat()->add_lease_tokens(l);
    Send(env);
  }
  // RESULT for `assign` carrying `result` (key and seed filled in from the assignment).
  void SendResult(const proto::Assign& assign, proto::JobResult result) {
    proto::Envelope env;
    env.mutable_result()->set_lease_token(assign.lease_token());
    env.mutable_result()->set_worker_id(id_);
    result.set_key(assign.job().key());
    result.set_applied_seed(assign.job().seed());
    *env.mutable_result()->mutable_result() = std::move(result);
    Send(env);
  }
  // The next message of a kind (others are skipped), or nothing within the timeout.
  std::optional<proto::Envelope> Next(proto::Envelope::BodyCase kind,
                                      std::chrono::milliseconds timeout = std::chrono::seconds(10)) {
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    while (std::chrono::steady_clock::now() < deadline) {
      zmq::pollitem_t items[] = {{socket_.handle(), 0, ZMQ_POLLIN, 0}};
      zmq::poll(items, 1, std::chrono::milliseconds(50));
      zmq::message_t msg;
      while (socket_.recv(msg, zmq::recv_flags::dontwait)) {
        auto env = DecodeEnvelope(msg.to_string_view());
        if (env.ok() && env->body_case() == kind) return *env;
      }
    }
    return std::nullopt;
  }

 private:
  std::string id_;
  zmq::context_t context_{1};
  zmq::socket_t socket_{context_, zmq::socket_type::dealer};
};

}  // namespace vabs::testing
