// The dispatcher (coordinator/dispatcher.h) driven by plain calls with an injected clock, for
// its tests: a Harness over a plan, and helpers that read the Actions it returns.
#pragma once

#include <chrono>
#include <functional>
#include <optional>
#include <string>
#include <variant>
#include <vector>

#include "coordinator/dispatcher.h"
#include "shared/log.h"

namespace vabs::coordinator::testing {

inline proto::JobSpec Spec(const std::string& key, const std::string& stage,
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
    o.heartbeat_interval = std::chrono::milliseconds(1000);
    o.liveness = 3;
    o.resume_grace = std::chrono::milliseconds(10000);
    o.prefetch = 0;
    o.max_attempts = 3;
    o.token_seed = 42;
    return o;
  }

  Dispatcher& d() { return d_; }
  const proto::JobSpec& spec(uint32_t i) const { return plan_[i]; }
  void Advance(std::chrono::milliseconds dt) { now += dt; }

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

inline std::vector<std::string> EventKinds(const Actions& a) {
  std::vector<std::string> kinds;
  for (const auto& e : a.events) kinds.push_back(e.kind);
  return kinds;
}

inline int CountSends(const Actions& a, proto::Envelope::BodyCase body) {
  int n = 0;
  for (const auto& s : a.sends) n += s.message.body_case() == body;
  return n;
}

inline std::vector<proto::JobSpec> Independent(int n) {
  std::vector<proto::JobSpec> plan;
  for (int i = 0; i < n; ++i) plan.push_back(Spec("job" + std::to_string(i), "noop"));
  return plan;
}

}  // namespace vabs::coordinator::testing
