// The coordinator's state machine: workers, leases (heartbeats, expiry, time limits, restored
// leases after a restart), prefetch and hand-back, and what each message from a worker does
// to the job table (job_table.h). Pure: every input comes with `now`, nothing is sent or
// written here; what to write and send is collected in an Actions (actions.h) that the ZeroMQ
// adapter (coordinator.cc) takes after each call, writes into the batch transaction and sends
// after its commit.
#pragma once

#include <chrono>
#include <cstdint>
#include <deque>
#include <optional>
#include <random>
#include <string>
#include <unordered_map>
#include <unordered_set>
#include <vector>

#include "coordinator/actions.h"
#include "coordinator/coordinator.h"
#include "coordinator/job_table.h"
#include "results/state_store.h"
#include "shared/proto/job.pb.h"
#include "shared/proto/protocol.pb.h"

namespace vabs::coordinator {

using Clock = std::chrono::steady_clock;

struct DispatcherOptions {
  std::chrono::milliseconds heartbeat_interval{1000};
  int liveness = 3;  // heartbeats missed before a worker (and its leases) is lost
  // How long a lease restored from the file waits for its worker to name it (resolved: > 0).
  std::chrono::milliseconds resume_grace{38000};
  int prefetch = 1;         // jobs queued on a worker beyond the one it runs
  int64_t max_job_s = 0;    // longest attempt; 0: DefaultMaxJobSeconds of the kind
  int max_attempts = 3;     // failed or lost attempts before a job is failed
  uint64_t token_seed = 0;  // lease tokens: the coordinator seeds it from std::random_device
};

// A lease: one attempt of one job, held by one worker connection.
struct Lease {
  uint32_t job = 0;
  std::string identity;  // ROUTER identity of the holder; empty after a restart until claimed
  results::Attempt attempt;
  Clock::time_point deadline;
  // When it became its worker's running job (the front of its list); max while queued.
  Clock::time_point run_started = Clock::time_point::max();
  bool restored = false;  // from the file after a restart, not yet claimed by its worker
  bool revoking = false;  // asked back (queued, not started) for an idle worker
  // For the running list: the job's grid labels (from its spec) and its latest progress.
  std::string variant;
  int64_t training_seed = -1;  // -1: none
  bool has_progress = false;
  results::ProgressRow progress;
  Clock::time_point progress_at;
};

struct Worker {
  std::string id;  // from READY (or a heartbeat), for the file and the logs
  std::string hostname;
  int threads = 1;
  bool registered = false;          // sent READY to this coordinator
  int capacity = 1;                 // leases it may hold: one running + the prefetch
  std::vector<std::string> leases;  // running first, then queued on the worker
  Clock::time_point last_seen;
  int64_t jobs_done = 0;
  bool in_idle_queue = false;      // listed in the idle queue (at most once)
  bool in_prefetch_queue = false;  // listed in the prefetch queue (at most once)
};

// A job handed out by AssignReadyJobs: the adapter loads its spec and sends the ASSIGN.
struct Assignment {
  uint32_t job = 0;
  std::string identity;
  std::string lease_token;
  int attempt = 0;
};

// A successful RESULT that passed the checks: the adapter stores it (results::StateStore::MarkDone)
// and reports how that went with Dispatcher::ResultStored.
struct ResultToStore {
  uint32_t job = 0;
  std::string identity;
  results::Attempt attempt;
};

// Not thread safe (the coordinator's loop).
class Dispatcher {
 public:
  // `adaptive` (may be null, not owned) is told of jobs as they enter the DAG and end.
  Dispatcher(DispatcherOptions options, AdaptiveSeeds* adaptive);

  JobTable& jobs() { return jobs_; }
  const JobTable& jobs() const { return jobs_; }
  // What the calls since the last TakeActions decided, in order; leaves none behind.
  Actions TakeActions();
  // The wall time stamped into attempts and progress rows ("2026-12-12T13:45:01.123Z", from
  // results::StateStore::now()); the adapter sets it once per loop iteration.
  void SetWallTime(const std::string& iso) { wall_time_ = iso; }

  // ---- resume (building) ----
  // A job's row from the file; a running one gets its lease back, restored: it waits
  // resume_grace for its worker to name it. Returns the job's index (nullopt: not planned).
  std::optional<uint32_t> Restore(const results::StoredJob& row, Clock::time_point now);
  // The grid labels of a lease (from its job's spec), for the running list.
  void SetLabels(const std::string& lease_token, const proto::JobLabels& labels);
  // The attempt the file says runs job `i`, if its lease was restored (nullptr if none).
  const results::Attempt* RestoredAttempt(uint32_t i) const;
  // Job `i` was found done in the artifact store: done without running, its lease (if any)
  // ended.
  void Imported(uint32_t i);
  // Ends building (JobTable::FinishBuilding).
  void FinishBuilding();

  // ---- messages (each accepted message first goes through Touch) ----
  // Any message counts as a heartbeat of its sender and of the leases it holds.
  void Touch(const std::string& identity, Clock::time_point now);
  void OnReady(const std::string& identity, const proto::Ready& ready, Clock::time_point now);
  void OnHeartbeat(const std::string& identity, const proto::Heartbeat& hb, Clock::time_point now);
  void OnProgress(const std::string& identity, const proto::Progress& p, Clock::time_point now);
  // A RESULT: acknowledged (a stale or re-sent one quietly), refused (not from the holder), a
  // failed attempt (a failure, or a result that cannot be right), or, for a success that
  // passed the checks, returned for the adapter to store; then call ResultStored.
  std::optional<ResultToStore> OnResult(const std::string& identity, const proto::Result& msg,
                                        Clock::time_point now);
  // `stored`: how results::StateStore::MarkDone went. OK: the job is done. Else its attempt failed
  // deterministically (the same job would produce the same rows again).
  void ResultStored(const ResultToStore& r, const proto::JobResult& result, const Status& stored);
  void OnRelease(const std::string& identity, const proto::Release& msg, Clock::time_point now);
  // The peer was banned (peer_guard.h): its leases are lost and it is forgotten.
  void DropWorker(const std::string& identity, Clock::time_point now);

  // ---- timers ----
  // Workers that missed their heartbeats (their leases lost), leases without a heartbeat or
  // not claimed after a restart, and jobs past their time limit (revoked, a failed attempt).
  void Expire(Clock::time_point now);
  // Hands out ready jobs while a worker can take one: an idle worker first; a queue slot
  // (prefetch) only when no idle worker waits.
  std::vector<Assignment> AssignReadyJobs(Clock::time_point now);
  // No worker idles while another hoards: with nothing ready and workers idle, asks workers
  // that have jobs queued (not started) to hand one back each, for the idle ones.
  void RebalanceQueuedJobs();
  // Stopping with jobs still out: each holder is told to stop its job, and the attempt ends
  // as interrupted (pending for the next run of the same command).
  void StopHeldJobs(Clock::time_point now);
  // The study is over: every worker is recorded gone and told so.
  void SayGoodbye(const std::string& reason);

  // ---- reading ----
  // Leases held by connected workers (what a stop waits for).
  size_t HeldLeases() const;
  bool Finished() const { return jobs_.Finished(); }
  const std::unordered_map<std::string, Worker>& workers() const { return workers_; }
  const std::unordered_map<std::string, Lease>& leases() const { return leases_; }
  // The job counts, workers alive and the running list of a snapshot.
  void FillSnapshot(Clock::time_point now, Snapshot* s) const;
  std::chrono::milliseconds expiry() const {
    return options_.heartbeat_interval * options_.liveness;
  }

 private:
  int64_t MaxJobSeconds(const Job& job) const;
  void Event(std::string kind, std::string detail);
  void Queue(const std::string& identity, proto::Envelope message);
  void AcceptProgress(Lease& lease, const proto::Progress& p, const std::string& who,
                      Clock::time_point now);
  void FinishResult(const std::string& identity, const std::string& token);
  // Removes a lease from the table and from its holder's list (the holder's next lease is
  // then its running job); returns it.
  Lease TakeLease(std::unordered_map<std::string, Lease>::iterator it, Clock::time_point now);
  void DropLease(const std::string& identity, const std::string& token, Clock::time_point now);
  void MarkRunning(Worker& w, Clock::time_point now);
  void Unrestore(Lease& lease);
  void LoseRestoredLeasesOf(const std::string& id, const std::unordered_set<std::string>& held,
                            Clock::time_point now);
  void LoseWorkerLeases(Worker& w, const std::string& why, Clock::time_point now);
  void LoseLease(const std::string& token, const std::string& why, results::AttemptEnd end,
                 Clock::time_point now);
  void TimeOut(const std::string& token, int64_t limit_s, Clock::time_point now);
  void FailAttempt(const Lease& lease, results::AttemptEnd end, const std::string& error,
                   bool deterministic);
  void ForgetWorker(const std::string& identity);
  void AskToRegister(const std::string& identity);
  void RememberToken(const std::string& token);
  Worker* PickWorker(std::string* identity);
  void OfferSlots(const std::string& identity, Worker& w);
  void WriteWorker(const Worker& w, const char* state);

  DispatcherOptions options_;
  JobTable jobs_;
  Actions out_;
  std::unordered_map<std::string, Lease> leases_;
  std::unordered_map<std::string, Worker> workers_;
  std::unordered_map<std::string, std::string> identity_of_;  // worker id -> ROUTER identity
  // Workers that hold nothing, in the order they became idle, and workers with a free queue
  // slot, round robin. Each worker is listed at most once in each (flags on Worker), so both
  // stay bounded by the number of workers; entries may be stale and are checked when taken.
  std::deque<std::string> idle_;
  std::deque<std::string> prefetch_;
  // Restored leases not yet claimed, per worker id (so a READY or heartbeat can free them),
  // and by job while building (for imports).
  std::unordered_map<std::string, int> restored_of_;
  std::unordered_map<uint32_t, std::string> restored_job_;
  // Lease tokens of the latest accepted results: a re-sent result is acknowledged quietly.
  std::deque<std::string> recent_tokens_;
  std::unordered_set<std::string> recent_set_;
  std::mt19937_64 token_rng_;
  std::string wall_time_;
};

}  // namespace vabs::coordinator
