// The coordinator's state machine (dispatcher.h): what each message and each timer does to
// workers, leases and jobs. Every change is recorded in out_ for the adapter.
#include "coordinator/dispatcher.h"

#include <algorithm>
#include <cmath>

#include "shared/job_kinds.h"
#include "shared/log.h"
#include "shared/wire.h"

namespace vabs::coordinator {
namespace {

void SetLeaseLabels(const proto::JobLabels& labels, Lease* lease) {
  lease->variant = labels.variant();
  lease->training_seed =
      labels.has_training_seed() ? static_cast<int64_t>(labels.training_seed()) : -1;
}

// Why a PROGRESS cannot be right ("" if it can): the field and its value.
std::string BadProgressField(const proto::Progress& p) {
  auto real = [](const char* name, double v, bool non_negative) -> std::string {
    if (std::isnan(v)) return std::string(name) + " is NaN";
    if (!std::isfinite(v)) return std::string(name) + " is infinite";
    if (non_negative && v < 0)
      return std::string(name) + " is negative (" + std::to_string(v) + ")";
    return "";
  };
  if (p.step() < 0) return "step is negative (" + std::to_string(p.step()) + ")";
  if (p.total_steps() < 0)
    return "total_steps is negative (" + std::to_string(p.total_steps()) + ")";
  if (p.step() > p.total_steps()) {
    return "step " + std::to_string(p.step()) + " is past total_steps " +
           std::to_string(p.total_steps());
  }
  for (std::string bad : {real("loss", p.loss(), false), real("eta_s", p.eta_s(), true),
                          real("samples_per_s", p.samples_per_s(), true)}) {
    if (!bad.empty()) return bad;
  }
  return "";
}

// A worker runs one job at a time (worker/worker.h); its `threads` are the threads of that job.
constexpr int kJobsPerWorker = 1;

proto::Envelope Revoke(const std::string& token, const std::string& reason) {
  proto::Envelope revoke;
  revoke.mutable_revoke()->add_lease_tokens(token);
  revoke.mutable_revoke()->set_reason(reason);
  return revoke;
}

}  // namespace

Dispatcher::Dispatcher(DispatcherOptions options, AdaptiveSeeds* adaptive)
    : options_(std::move(options)),
      jobs_(options_.max_attempts, adaptive),
      token_rng_(options_.token_seed) {}

Actions Dispatcher::TakeActions() {
  Actions taken = std::move(out_);
  out_ = Actions();
  return taken;
}

int64_t Dispatcher::MaxJobSeconds(const Job& job) const {
  return options_.max_job_s > 0 ? options_.max_job_s : DefaultMaxJobSeconds(job.kind);
}

void Dispatcher::Event(std::string kind, std::string detail) {
  out_.events.push_back({std::move(kind), std::move(detail)});
}

void Dispatcher::Queue(const std::string& identity, proto::Envelope message) {
  out_.sends.push_back({identity, std::move(message)});
}

void Dispatcher::WriteWorker(const Worker& w, const char* state) {
  // A worker without an id (never sent READY) is not recorded.
  if (w.id.empty()) return;
  out_.writes.push_back(WorkerWrite{w.id, w.hostname, w.threads, state, w.jobs_done});
}

// ---- resume ---------------------------------------------------------------------------------

std::optional<uint32_t> Dispatcher::Restore(const results::StoredJob& row, Clock::time_point now) {
  const std::optional<uint32_t> i = jobs_.Find(row.key);
  if (!i) return std::nullopt;
  jobs_.Restore(*i, row);
  if (row.state == results::JobState::kRunning) {
    // A lease from before a restart: its worker may still deliver (it re-sends its result
    // and names its leases when it reconnects, which can take its longest backoff).
    Lease& lease = leases_[row.lease_token];
    lease = Lease();
    lease.job = *i;
    lease.attempt = results::Attempt{row.attempts, row.worker, row.lease_token, row.started_at,
                                     row.run_started_at};
    lease.deadline = now + options_.resume_grace;
    // One queued on its worker starts when its worker names it first (MarkRunning).
    if (!row.run_started_at.empty()) lease.run_started = now;
    lease.restored = true;
    ++restored_of_[row.worker];
    restored_job_[*i] = row.lease_token;
  }
  return i;
}

void Dispatcher::SetLabels(const std::string& lease_token, const proto::JobLabels& labels) {
  auto it = leases_.find(lease_token);
  if (it != leases_.end()) SetLeaseLabels(labels, &it->second);
}

const results::Attempt* Dispatcher::RestoredAttempt(uint32_t i) const {
  auto token = restored_job_.find(i);
  if (token == restored_job_.end()) return nullptr;
  auto lease = leases_.find(token->second);
  return lease == leases_.end() ? nullptr : &lease->second.attempt;
}

void Dispatcher::Imported(uint32_t i) {
  if (auto token = restored_job_.find(i); token != restored_job_.end()) {
    auto lease = leases_.find(token->second);
    if (lease != leases_.end()) {
      Unrestore(lease->second);
      leases_.erase(lease);
    }
    restored_job_.erase(token);
  }
  jobs_.MarkImported(i);
}

void Dispatcher::FinishBuilding() {
  jobs_.FinishBuilding(&out_);
  restored_job_ = {};
}

// ---- messages -------------------------------------------------------------------------------

void Dispatcher::Touch(const std::string& identity, Clock::time_point now) {
  Worker& w = workers_[identity];
  w.last_seen = now;
  for (const auto& token : w.leases) {
    auto it = leases_.find(token);
    if (it != leases_.end()) it->second.deadline = now + expiry();
  }
}

void Dispatcher::OnReady(const std::string& identity, const proto::Ready& ready,
                         Clock::time_point now) {
  Worker& w = workers_[identity];
  // READY while holding leases: the worker restarted and lost those jobs.
  LoseWorkerLeases(w, "worker " + w.id + " restarted", now);
  // The same worker id on another connection: that process is gone (it restarted).
  auto previous = identity_of_.find(ready.worker_id());
  if (previous != identity_of_.end() && previous->second != identity) {
    const std::string old_identity = previous->second;
    auto old = workers_.find(old_identity);
    if (old != workers_.end()) {
      LoseWorkerLeases(old->second, "worker " + ready.worker_id() + " restarted", now);
      ForgetWorker(old_identity);
    }
  }
  // Leases restored from before a coordinator restart that this worker no longer holds.
  LoseRestoredLeasesOf(ready.worker_id(), {}, now);
  const bool fresh = !w.registered;
  w.registered = true;
  w.id = ready.worker_id();
  w.hostname = ready.hostname();
  w.threads = ready.threads();
  w.capacity = kJobsPerWorker + options_.prefetch;
  identity_of_[w.id] = identity;
  if (fresh) {
    VABS_LOG(Info) << "worker " << w.id << " ready (" << ready.code_version() << ")";
  }
  WriteWorker(w, "idle");
  OfferSlots(identity, w);
}

// A heartbeat names every lease the worker holds (and the results it has not seen acked): a
// lease it names that lives on another connection is re-bound to this one (the worker
// reconnected, or this coordinator restarted); one this coordinator does not hold is revoked,
// so the worker stops a doomed job; a restored lease of this worker it does not name is gone.
void Dispatcher::OnHeartbeat(const std::string& identity, const proto::Heartbeat& hb,
                             Clock::time_point now) {
  Worker& w = workers_[identity];
  if (!hb.worker_id().empty() && w.id.empty()) w.id = hb.worker_id();
  std::vector<std::string> named(hb.lease_tokens().begin(), hb.lease_tokens().end());
  if (!hb.lease_token().empty() &&
      std::find(named.begin(), named.end(), hb.lease_token()) == named.end()) {
    named.insert(named.begin(), hb.lease_token());
  }
  proto::Envelope revoke;
  for (const auto& token : named) {
    if (std::find(w.leases.begin(), w.leases.end(), token) != w.leases.end()) continue;
    auto it = leases_.find(token);
    if (it != leases_.end() && !hb.worker_id().empty() && !it->second.attempt.worker.empty() &&
        hb.worker_id() != it->second.attempt.worker) {
      Event("lease_of_another_worker",
            hb.worker_id() + " names a lease of " + it->second.attempt.worker);
      it = leases_.end();
    }
    if (it == leases_.end()) {
      revoke.mutable_revoke()->add_lease_tokens(token);
      continue;
    }
    Lease& lease = it->second;
    if (!lease.identity.empty()) DropLease(lease.identity, token, now);
    Unrestore(lease);
    lease.identity = identity;
    lease.deadline = now + expiry();
    w.leases.push_back(token);
  }
  MarkRunning(w, now);
  if (!hb.worker_id().empty()) {
    LoseRestoredLeasesOf(hb.worker_id(),
                         std::unordered_set<std::string>(named.begin(), named.end()), now);
  }
  if (revoke.has_revoke()) {
    revoke.mutable_revoke()->set_reason(
        "this coordinator holds no such lease (it expired, timed out or went to another "
        "worker); drop the job");
    Queue(identity, std::move(revoke));
  }
  if (!w.registered && named.empty()) AskToRegister(identity);
}

// PROGRESS is kept (in memory now, in job_progress with the next batch) only from the worker
// holding the lease and only with values that can be right. A refusal is counted and logged,
// naming the worker and the field; the progress stored before it stays.
void Dispatcher::OnProgress(const std::string& identity, const proto::Progress& p,
                            Clock::time_point now) {
  const Worker& w = workers_[identity];
  const std::string who = "worker " + (w.id.empty() ? std::string("(unregistered)") : w.id);
  auto it = leases_.find(p.lease_token());
  if (it == leases_.end()) {
    Event("stale_progress",
          who + " sent PROGRESS for lease " + p.lease_token() + ", which is not current");
    return;
  }
  Lease& lease = it->second;
  if (lease.identity != identity) {
    Event("progress_from_non_holder",
          who + " sent PROGRESS for job " + jobs_.job(lease.job).key.substr(0, 12) +
              ", whose lease " + p.lease_token() + " is held by " + lease.attempt.worker);
    return;
  }
  AcceptProgress(lease, p, who, now);
}

// Keeps `p` as the lease's latest progress if its values can be right, else counts the
// refusal (naming `who` and the field) and keeps what was there.
void Dispatcher::AcceptProgress(Lease& lease, const proto::Progress& p, const std::string& who,
                                Clock::time_point now) {
  const Job& job = jobs_.job(lease.job);
  if (const std::string bad = BadProgressField(p); !bad.empty()) {
    Event("bad_progress", who + ": PROGRESS of job " + job.key.substr(0, 12) + " refused: " + bad);
    return;
  }
  lease.has_progress = true;
  lease.progress_at = now;
  results::ProgressRow& row = lease.progress;
  row.attempt = lease.attempt.number;
  row.worker = lease.attempt.worker;
  row.step = p.step();
  row.total_steps = p.total_steps();
  row.loss = p.loss();
  row.samples_per_s = p.samples_per_s();
  row.eta_s = p.eta_s();
  row.updated_at = wall_time_;
  out_.writes.push_back(ProgressWrite{job.id, job.key, row});
}

std::optional<ResultToStore> Dispatcher::OnResult(const std::string& identity,
                                                  const proto::Result& msg, Clock::time_point now) {
  const std::string& token = msg.lease_token();
  Worker& w = workers_[identity];
  auto it = leases_.find(token);
  if (it == leases_.end()) {
    // A re-sent result that was committed already, or one whose lease is gone: either way the
    // worker may forget it.
    if (recent_set_.count(token) == 0) Event("stale_result", "lease " + token + " is not current");
    proto::Envelope ack;
    ack.mutable_ack()->set_lease_token(token);
    Queue(identity, std::move(ack));
    if (!w.registered) AskToRegister(identity);
    return std::nullopt;
  }
  const bool holder = it->second.identity == identity ||
                      (!msg.worker_id().empty() && msg.worker_id() == it->second.attempt.worker);
  if (!holder) {
    Event("result_from_non_holder", "lease " + token + " is held by " + it->second.attempt.worker +
                                        ", not " +
                                        (msg.worker_id().empty() ? w.id : msg.worker_id()));
    return std::nullopt;
  }
  // Where the job ended, if no heartbeat carried it; written with the result's batch.
  if (msg.has_progress()) AcceptProgress(it->second, msg.progress(), "worker " + w.id, now);
  const Lease lease = TakeLease(it, now);
  const Job& job = jobs_.job(lease.job);
  const proto::JobResult& r = msg.result();
  std::string rejected;
  if (r.key() != job.key) {
    rejected = "result names key " + r.key().substr(0, 12);
  } else if (r.applied_seed() != job.seed) {
    rejected = "applied seed " + std::to_string(r.applied_seed()) + " is not the job's " +
               std::to_string(job.seed);
  } else if (Status valid = r.ok() ? CheckJobResult(r) : Status::Ok(); !valid.ok()) {
    rejected = valid.message();  // only a success writes rows; a failure keeps its error
  }
  if (!rejected.empty()) {
    // A result that cannot be recorded is the job's outcome, never the coordinator's end: the
    // same job would produce it again.
    Event("rejected_result", job.key.substr(0, 12) + ": " + rejected);
    FailAttempt(lease, results::AttemptEnd::kFailed, "result rejected: " + rejected, true);
  } else if (r.ok()) {
    return ResultToStore{lease.job, identity, lease.attempt};
  } else {
    FailAttempt(lease, results::AttemptEnd::kFailed, r.error().substr(0, kMaxTextBytes),
                r.failure() == proto::DETERMINISTIC);
  }
  FinishResult(identity, token);
  return std::nullopt;
}

void Dispatcher::ResultStored(const ResultToStore& stored_result, const proto::JobResult& r,
                              const Status& stored) {
  const uint32_t i = stored_result.job;
  const results::Attempt& attempt = stored_result.attempt;
  const Job& job = jobs_.job(i);
  if (stored.ok()) {
    for (const auto& m : r.metrics()) {
      if (m.name() == "resumed_from" && m.value() > 0) {
        VABS_LOG(Info) << "job " << job.key.substr(0, 12) << " (attempt " << attempt.number
                       << " on " << attempt.worker << ") resumed from its checkpoint at step "
                       << static_cast<int64_t>(m.value());
      }
    }
    jobs_.Complete(i, r.wall_s());
    ++workers_[stored_result.identity].jobs_done;
  } else {
    Event("rejected_result", job.key.substr(0, 12) + ": " + stored.message());
    jobs_.FailAttempt(i, attempt, results::AttemptEnd::kFailed,
                      "result rejected: " + stored.message(), true, &out_);
  }
  FinishResult(stored_result.identity, attempt.lease_token);
}

// The end of every RESULT of a current lease: acknowledged, remembered (a re-send is acked
// quietly), and the worker is free for the next job without another READY.
void Dispatcher::FinishResult(const std::string& identity, const std::string& token) {
  RememberToken(token);
  proto::Envelope ack;
  ack.mutable_ack()->set_lease_token(token);
  Queue(identity, std::move(ack));
  Worker& w = workers_[identity];
  if (w.registered)
    OfferSlots(identity, w);
  else
    AskToRegister(identity);
}

// A RELEASE gives one job back. With `leaving` the worker exits (SIGTERM, shutdown): whatever
// else it holds goes back too, as preemptions. Without, it stays: the job was asked back for an
// idle worker (not counted) or stopped on its own (a preemption).
void Dispatcher::OnRelease(const std::string& identity, const proto::Release& msg,
                           Clock::time_point now) {
  Worker& w = workers_[identity];
  const std::string why = "preempted: " + (msg.reason().empty() ? "released" : msg.reason());
  auto it = leases_.find(msg.lease_token());
  if (it != leases_.end() && (it->second.identity == identity || it->second.identity.empty())) {
    const Lease lease = TakeLease(it, now);
    const bool moved = lease.revoking && !msg.leaving();
    VABS_LOG(Info) << "job " << jobs_.job(lease.job).key.substr(0, 12) << " released by " << w.id
                   << " (" << msg.reason() << "); requeued, not counted as a failure";
    FailAttempt(lease, moved ? results::AttemptEnd::kInterrupted : results::AttemptEnd::kPreempted,
                moved ? "moved to an idle worker before it started" : why, false);
  }
  if (!msg.leaving()) {
    if (w.registered) OfferSlots(identity, w);
    return;
  }
  // A worker that leaves on a fresh connection (SIGTERM between reconnects) leaves the
  // connection it registered on too.
  std::vector<std::string> connections = {identity};
  if (auto first = identity_of_.find(w.id);
      !w.id.empty() && first != identity_of_.end() && first->second != identity) {
    connections.push_back(first->second);
  }
  const Worker* registered = nullptr;  // the record of the connection it registered on
  for (const auto& connection : connections) {
    auto held = workers_.find(connection);
    if (held == workers_.end()) continue;
    if (registered == nullptr && held->second.registered) registered = &held->second;
    for (const auto& token : std::vector<std::string>(held->second.leases)) {
      auto other = leases_.find(token);
      if (other == leases_.end()) continue;
      const Lease lease = other->second;
      leases_.erase(other);
      DropLease(connection, token, now);
      FailAttempt(lease, results::AttemptEnd::kPreempted, why, false);
    }
  }
  if (registered != nullptr) WriteWorker(*registered, "gone");
  for (const auto& connection : connections) ForgetWorker(connection);  // it is leaving
}

void Dispatcher::DropWorker(const std::string& identity, Clock::time_point now) {
  auto w = workers_.find(identity);
  if (w == workers_.end()) return;
  LoseWorkerLeases(w->second, "worker " + w->second.id + " was dropped", now);
  WriteWorker(w->second, "dropped");
  ForgetWorker(identity);
}

// ---- leases ---------------------------------------------------------------------------------

Lease Dispatcher::TakeLease(std::unordered_map<std::string, Lease>::iterator it,
                            Clock::time_point now) {
  const std::string token = it->first;
  Lease lease = std::move(it->second);
  Unrestore(lease);
  leases_.erase(it);
  DropLease(lease.identity, token, now);
  return lease;
}

void Dispatcher::DropLease(const std::string& identity, const std::string& token,
                           Clock::time_point now) {
  auto w = workers_.find(identity);
  if (w == workers_.end()) return;
  auto& held = w->second.leases;
  held.erase(std::remove(held.begin(), held.end(), token), held.end());
  MarkRunning(w->second, now);
}

// The worker runs its leases in order: the front one is running from now, if not before. Its
// run start goes into the file with the batch (jobs.run_started_at, and the attempt's work
// when it ends); a queued (prefetched) lease has none until then.
void Dispatcher::MarkRunning(Worker& w, Clock::time_point now) {
  if (w.leases.empty()) return;
  auto it = leases_.find(w.leases.front());
  if (it != leases_.end() && it->second.run_started == Clock::time_point::max()) {
    Lease& lease = it->second;
    lease.run_started = now;
    lease.attempt.run_started_at = wall_time_;
    out_.writes.push_back(
        MarkStartedWrite{jobs_.job(lease.job).id, lease.attempt.number, wall_time_});
  }
}

// A restored lease is claimed (or ends): it no longer waits for its worker.
void Dispatcher::Unrestore(Lease& lease) {
  if (!lease.restored) return;
  lease.restored = false;
  auto it = restored_of_.find(lease.attempt.worker);
  if (it != restored_of_.end() && --it->second <= 0) restored_of_.erase(it);
}

// Ends the restored leases of worker `id` that it does not hold (not in `held`): not a
// failure, the coordinator's restart cost them.
void Dispatcher::LoseRestoredLeasesOf(const std::string& id,
                                      const std::unordered_set<std::string>& held,
                                      Clock::time_point now) {
  if (id.empty() || restored_of_.count(id) == 0) return;
  std::vector<std::string> gone;
  for (const auto& [token, lease] : leases_) {
    if (lease.restored && lease.attempt.worker == id && held.count(token) == 0) {
      gone.push_back(token);
    }
  }
  for (const auto& token : gone) {
    LoseLease(token, "worker " + id + " no longer holds it after the coordinator restarted",
              results::AttemptEnd::kInterrupted, now);
  }
}

// Every lease of a worker that is gone: the running one is lost (a failure), the queued ones
// never started (not counted).
void Dispatcher::LoseWorkerLeases(Worker& w, const std::string& why, Clock::time_point now) {
  const std::vector<std::string> held = w.leases;
  for (size_t i = 0; i < held.size(); ++i) {
    LoseLease(held[i], why, i == 0 ? results::AttemptEnd::kLost : results::AttemptEnd::kInterrupted,
              now);
  }
  w.leases.clear();
}

void Dispatcher::LoseLease(const std::string& token, const std::string& why,
                           results::AttemptEnd end, Clock::time_point now) {
  auto it = leases_.find(token);
  if (it == leases_.end()) return;
  const Lease lease = TakeLease(it, now);
  VABS_LOG(Warning) << "lease of job " << jobs_.job(lease.job).key.substr(0, 12) << " attempt "
                    << lease.attempt.number << " lost: " << why << "; requeued"
                    << (end == results::AttemptEnd::kLost ? "" : " (not counted as a failure)");
  FailAttempt(lease, end, "lost: " + why, false);
}

void Dispatcher::FailAttempt(const Lease& lease, results::AttemptEnd end, const std::string& error,
                             bool deterministic) {
  jobs_.FailAttempt(lease.job, lease.attempt, end, error, deterministic, &out_);
}

void Dispatcher::ForgetWorker(const std::string& identity) {
  auto w = workers_.find(identity);
  if (w == workers_.end()) return;
  auto id = identity_of_.find(w->second.id);
  if (id != identity_of_.end() && id->second == identity) identity_of_.erase(id);
  workers_.erase(w);
}

void Dispatcher::AskToRegister(const std::string& identity) {
  proto::Envelope reply;
  reply.mutable_idle()->set_retry_ms(0);  // "send READY"
  Queue(identity, std::move(reply));
}

void Dispatcher::RememberToken(const std::string& token) {
  constexpr size_t kRemembered = 4096;
  if (recent_set_.insert(token).second) recent_tokens_.push_back(token);
  while (recent_tokens_.size() > kRemembered) {
    recent_set_.erase(recent_tokens_.front());
    recent_tokens_.pop_front();
  }
}

// ---- timers ---------------------------------------------------------------------------------

void Dispatcher::Expire(Clock::time_point now) {
  std::vector<std::string> lost_workers;
  for (const auto& [identity, w] : workers_) {
    if (now - w.last_seen > expiry()) lost_workers.push_back(identity);
  }
  for (const auto& identity : lost_workers) {
    Worker& w = workers_[identity];
    if (w.registered || !w.leases.empty()) {
      VABS_LOG(Warning) << "worker " << (w.id.empty() ? "(unregistered)" : w.id) << " missed "
                        << options_.liveness << " heartbeats";
    }
    LoseWorkerLeases(w, "worker " + w.id + " missed its heartbeats", now);
    if (w.registered) WriteWorker(w, "lost");
    ForgetWorker(identity);
  }
  std::vector<std::pair<std::string, bool>> expired;  // token, restored
  std::vector<std::pair<std::string, int64_t>> timed_out;
  for (const auto& [token, lease] : leases_) {
    if (now > lease.deadline) {
      expired.emplace_back(token, lease.restored);
    } else if (lease.run_started != Clock::time_point::max()) {
      const int64_t limit = MaxJobSeconds(jobs_.job(lease.job));
      if (now - lease.run_started > std::chrono::seconds(limit)) {
        timed_out.emplace_back(token, limit);
      }
    }
  }
  for (const auto& [token, restored] : expired) {
    if (restored) {
      LoseLease(token,
                "not claimed within " + std::to_string(options_.resume_grace.count()) +
                    " ms of the coordinator's restart",
                results::AttemptEnd::kInterrupted, now);
    } else {
      LoseLease(token, "no heartbeat for this lease", results::AttemptEnd::kLost, now);
    }
  }
  for (const auto& [token, limit] : timed_out) TimeOut(token, limit, now);
}

// A job that runs (and heartbeats) past its limit: a failed attempt, and the worker is told to
// stop it.
void Dispatcher::TimeOut(const std::string& token, int64_t limit_s, Clock::time_point now) {
  auto it = leases_.find(token);
  if (it == leases_.end()) return;
  const Lease lease = TakeLease(it, now);
  const std::string error = "timed out after " + std::to_string(limit_s) + " s" +
                            (options_.max_job_s > 0 ? " (retry.max_job_s of the study)"
                                                    : " (the default limit of its kind; set "
                                                      "retry.max_job_s in the study to change "
                                                      "it)");
  if (!lease.identity.empty()) Queue(lease.identity, Revoke(token, error));
  FailAttempt(lease, results::AttemptEnd::kFailed, error, false);
}

void Dispatcher::StopHeldJobs(Clock::time_point now) {
  std::vector<std::string> tokens;
  for (const auto& [token, lease] : leases_) tokens.push_back(token);
  for (const auto& token : tokens) {
    const Lease lease = TakeLease(leases_.find(token), now);
    if (!lease.identity.empty()) {
      Queue(lease.identity, Revoke(token,
                                   "the coordinator is stopping; the job runs again when "
                                   "it is started again"));
    }
    FailAttempt(lease, results::AttemptEnd::kInterrupted, "interrupted: the coordinator stopped",
                false);
  }
  if (!tokens.empty()) {
    VABS_LOG(Info) << "stopping: told the workers to stop " << tokens.size() << " jobs";
  }
}

void Dispatcher::SayGoodbye(const std::string& reason) {
  for (const auto& [identity, w] : workers_) {
    if (w.registered) WriteWorker(w, "gone");
  }
  for (const auto& [identity, w] : workers_) {
    proto::Envelope bye;
    bye.mutable_shutdown()->set_reason(reason);
    Queue(identity, std::move(bye));
  }
}

}  // namespace vabs::coordinator
