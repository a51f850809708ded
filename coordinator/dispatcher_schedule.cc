// The dispatcher's scheduling half (dispatcher.h): which worker gets the next ready job,
// queue slots and hand-back, and what is out where for a snapshot.
#include <algorithm>
#include <cstdio>
#include <map>

#include "coordinator/dispatcher.h"

namespace vabs::coordinator {

// ---- scheduling -----------------------------------------------------------------------------

std::vector<Assignment> Dispatcher::AssignReadyJobs(Clock::time_point now) {
  std::vector<Assignment> assigned;
  while (jobs_.HasReady()) {
    std::string identity;
    Worker* w = PickWorker(&identity);
    if (w == nullptr) break;
    const uint32_t i = jobs_.PopReady();
    char token[17];
    std::snprintf(token, sizeof(token), "%016llx", static_cast<unsigned long long>(token_rng_()));
    const int attempt = jobs_.Start(i);
    out_.writes.push_back(MarkRunningWrite{jobs_.job(i).id, attempt, w->id, token});
    w->leases.push_back(token);
    Lease& lease = leases_[token];
    lease.job = i;
    lease.identity = identity;
    lease.attempt =
        results::Attempt{attempt, w->id, token, wall_time_, {}};  // started: MarkRunning
    lease.deadline = now + expiry();
    MarkRunning(*w, now);
    assigned.push_back({i, identity, token, attempt});
    OfferSlots(identity, *w);
  }
  return assigned;
}

// The worker that gets the next job: the longest-idle worker, else one with a free queue slot
// (round robin); nullptr if none can take one.
Worker* Dispatcher::PickWorker(std::string* identity) {
  while (!idle_.empty()) {
    *identity = idle_.front();
    idle_.pop_front();
    auto it = workers_.find(*identity);
    if (it == workers_.end()) continue;
    Worker& w = it->second;
    w.in_idle_queue = false;
    if (!w.registered) continue;
    if (w.leases.empty()) return &w;
    OfferSlots(*identity, w);  // no longer idle: maybe a queue slot
  }
  while (!prefetch_.empty()) {
    *identity = prefetch_.front();
    prefetch_.pop_front();
    auto it = workers_.find(*identity);
    if (it == workers_.end()) continue;
    Worker& w = it->second;
    w.in_prefetch_queue = false;
    if (w.registered && static_cast<int>(w.leases.size()) < w.capacity) return &w;
  }
  return nullptr;
}

// Lists a worker where its free capacity belongs: idle, or a free queue slot.
void Dispatcher::OfferSlots(const std::string& identity, Worker& w) {
  if (!w.registered) return;
  const int held = static_cast<int>(w.leases.size());
  if (held == 0) {
    if (!w.in_idle_queue) idle_.push_back(identity);
    w.in_idle_queue = true;
  } else if (held < w.capacity) {
    if (!w.in_prefetch_queue) prefetch_.push_back(identity);
    w.in_prefetch_queue = true;
  }
}

void Dispatcher::RebalanceQueuedJobs() {
  if (options_.prefetch == 0 || jobs_.HasReady()) return;
  int64_t idle_workers = 0;
  for (const auto& identity : idle_) {
    auto it = workers_.find(identity);
    idle_workers += it != workers_.end() && it->second.registered && it->second.leases.empty();
  }
  if (idle_workers == 0) return;
  std::vector<std::pair<std::string, Lease*>> candidates;  // holder, a queued lease
  for (auto& [identity, w] : workers_) {
    for (size_t k = w.leases.size(); k-- > 1;) {
      auto it = leases_.find(w.leases[k]);
      if (it == leases_.end()) continue;
      if (it->second.revoking)
        --idle_workers;  // already asked for
      else
        candidates.emplace_back(identity, &it->second);
    }
  }
  std::map<std::string, proto::Envelope> asks;
  for (auto& [identity, lease] : candidates) {
    if (idle_workers <= 0) break;
    lease->revoking = true;
    auto& env = asks[identity];
    env.mutable_revoke()->set_only_queued(true);
    env.mutable_revoke()->set_reason("a worker is idle: hand back a job you have not started");
    env.mutable_revoke()->add_lease_tokens(lease->attempt.lease_token);
    --idle_workers;
  }
  for (auto& [identity, env] : asks) Queue(identity, std::move(env));
}

// ---- reading --------------------------------------------------------------------------------

size_t Dispatcher::HeldLeases() const {
  size_t n = 0;
  for (const auto& [identity, w] : workers_) n += w.leases.size();
  return n;
}

void Dispatcher::FillSnapshot(Clock::time_point now, Snapshot* s) const {
  s->jobs = jobs_.counts();
  for (size_t i = 0; i < jobs_.stage_names().size(); ++i) {
    s->by_stage[jobs_.stage_names()[i]] = jobs_.stage_counts()[i];
  }
  s->imported = jobs_.imported();
  for (const auto& [identity, w] : workers_) s->workers_alive += w.registered ? 1 : 0;
  s->finished = Finished();
  // Jobs started on their workers (a queued lease waits behind its worker's running job).
  std::vector<const Lease*> started_leases;
  for (const auto& [token, lease] : leases_) {
    if (lease.run_started != Clock::time_point::max()) started_leases.push_back(&lease);
  }
  std::sort(started_leases.begin(), started_leases.end(),
            [](const Lease* a, const Lease* b) { return a->job < b->job; });
  s->queued = static_cast<int64_t>(leases_.size() - started_leases.size());
  for (const Lease* lease : started_leases) {
    const Job& job = jobs_.job(lease->job);
    RunningJob& r = s->running.emplace_back();
    r.key = job.key;
    r.stage = jobs_.stage_name(job.stage);
    r.variant = lease->variant;
    r.training_seed = lease->training_seed;
    r.worker = lease->attempt.worker;
    r.attempt = lease->attempt.number;
    if (!lease->has_progress) continue;
    const results::ProgressRow& p = lease->progress;
    r.has_progress = true;
    r.step = p.step;
    r.total_steps = p.total_steps;
    r.loss = p.loss;
    r.samples_per_s = p.samples_per_s;
    r.eta_s = p.eta_s;
    r.age_s = std::chrono::duration<double>(now - lease->progress_at).count();
  }
}

}  // namespace vabs::coordinator
