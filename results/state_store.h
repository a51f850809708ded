// The coordinator's durable state in the study's SQLite file (docs/design.md): the coordinator is
// the only writer; every state change goes through here, inside the caller's batch
// transaction, and is committed before the message announcing it is sent.
#pragma once

#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "shared/proto/job.pb.h"
#include "shared/status.h"

namespace vabs::results {

class Db;

enum class JobState : uint8_t { kPending = 0, kRunning = 1, kDone = 2, kFailed = 3 };
const char* JobStateName(JobState state);

// A job's row as the scheduler needs it on (re)start.
struct StoredJob {
  int64_t id = 0;  // jobs.id
  std::string key;
  JobState state = JobState::kPending;
  int attempts = 0;  // times handed out
  int failures = 0;  // attempts that failed or were lost (not preemptions)
  int preemptions = 0;
  std::string lease_token;
  std::string worker;
  std::string started_at;
  std::string run_started_at;  // "" while queued on its worker (prefetched), or from before v7
};

// One attempt of a job, written to job_attempts when it ends (one row write per attempt).
struct Attempt {
  int number = 0;
  std::string worker;
  std::string lease_token;
  std::string started_at;      // when it was handed out
  std::string run_started_at;  // when it began to run on its worker; "": it never did
};

// How an attempt ended (job_attempts.outcome). kFailed and kLost count as failures (toward
// max_attempts); kPreempted (the worker was stopped) counts as a preemption; kInterrupted is
// the orchestrator's own doing (a coordinator restart, a queued job moved to an idle worker or
// lost before it started) and counts as neither.
enum class AttemptEnd { kFailed, kLost, kPreempted, kInterrupted };

// The latest accepted PROGRESS of an attempt (a job_progress row).
struct ProgressRow {
  int attempt = 0;
  std::string worker;
  int64_t step = 0;
  int64_t total_steps = 0;
  double loss = 0.0;
  double samples_per_s = 0.0;
  double eta_s = 0.0;
  std::string updated_at;  // when the coordinator accepted it (NowIso)
};

// What RetryFailed put back to pending.
struct RetrySummary {
  int failed = 0;   // jobs that had failed themselves
  int blocked = 0;  // jobs that were blocked behind a failed input
  int missing = 0;  // done inputs of those whose output folder was gone: they run again too
  std::vector<std::string> keys;  // all of them, in id (plan) order
};

// Not thread safe: the coordinator's loop thread owns it.
class StateStore {
 public:
  // Opens (creating and migrating) the study file and takes an exclusive flock on
  // `db_path + ".lock"` for the life of the object. Unavailable if another coordinator
  // holds it (naming its pid), so two coordinators never share one file. The kernel drops the
  // lock when the process dies, so a kill -9 leaves nothing stale.
  static Result<std::unique_ptr<StateStore>> Open(const std::string& db_path);
  ~StateStore();

  // Registers a study and its jobs; idempotent, so a restart finds its rows. Jobs already in
  // the file (same key, from an earlier run) keep their state. A file holds one study:
  // FailedPrecondition, naming both studies and suggesting a new --db, if it holds another
  // study, or if a study of that name was planned from a different spec.
  Result<int64_t> RegisterStudy(const std::string& name, uint64_t seed,
                                const std::string& spec_text,
                                const std::vector<proto::JobSpec>& jobs);
  // Adds jobs to a registered study's DAG (adaptive seeds), inside the batch transaction;
  // returns their rows in `jobs` order (a key the file already has keeps its id and a done
  // state). Inputs must already be in the file.
  Result<std::vector<StoredJob>> AddJobs(int64_t study_id, const std::vector<proto::JobSpec>& jobs);
  // The rows of every job of the study.
  Result<std::vector<StoredJob>> LoadJobs(int64_t study_id);
  // The serialized JobSpec of a key.
  Result<std::string> LoadSpecBytes(int64_t id);

  // Batch transaction: Begin is a no-op if one is open; Commit is a no-op if none is.
  Status Begin();
  Status Commit();
  bool InTransaction() const { return in_transaction_; }

  // Jobs are named by jobs.id (StoredJob::id) and key.
  Status MarkRunning(int64_t id, int attempt, const std::string& worker,
                     const std::string& lease_token);
  // The attempt began to run on its worker at `at` (it had waited queued behind the worker's
  // running job, or was handed out to an idle worker). A no-op if the job has moved on to
  // another attempt or state.
  Status MarkStarted(int64_t id, int attempt, const std::string& at);
  // Stores the accepted result, its metrics and artifacts; the job becomes done, its wall_s
  // the work of all its attempts (this one's by the result's wall_s). All or
  // nothing (a savepoint): on error nothing of it stays in the batch transaction, and the
  // caller can record the job's failure instead.
  Status MarkDone(int64_t id, const std::string& key, const Attempt& attempt,
                  const proto::JobResult& result);
  // Ends an attempt that did not succeed. `final` makes the job failed (with `error`),
  // otherwise it goes back to pending. The attempt's work (job_attempts.wall_s) is the time
  // from attempt.run_started_at to now, 0 if it never started.
  Status EndAttempt(int64_t id, const std::string& key, const Attempt& attempt, AttemptEnd end,
                    const std::string& error, bool final);
  // A job that cannot run because an input failed.
  Status MarkBlocked(int64_t id, const std::string& error);
  // A job whose result was found in the artifact store: done without running. All or nothing,
  // like MarkDone. `attempt`: the attempt the file says was running it (a worker finished it
  // while no coordinator ran), recorded as the one that finished, with its worker.
  Status ImportDone(int64_t id, const std::string& key, const proto::JobResult& result,
                    const Attempt* attempt = nullptr);

  // Records a worker; a worker without an id (never sent READY) is not recorded.
  Status UpsertWorker(const std::string& id, const std::string& hostname, int threads,
                      const std::string& state, int64_t jobs_done);
  Status AddProtocolEvents(const std::map<std::string, int64_t>& counts);
  // Replaces the job's progress row, inside the batch transaction (opened if none is): the
  // caller batches updates so that progress never costs a commit of its own per message.
  Status WriteProgress(int64_t id, const std::string& key, const ProgressRow& progress);
  Status FinishStudy(int64_t study_id);
  // `vabs retry`: puts the failed jobs of the file whose stage is `stage` ("" = any) and whose
  // key starts with `key_prefix` ("" = any) back to pending with their failure count reset,
  // together with every failed job downstream of them (blocked behind them), and marks the
  // study unfinished, so that the next coordinator on the file runs them. A done job upstream
  // of them for which `output_exists(key)` is false (its damaged output was deleted) goes back
  // to pending too. Their attempt history stays. Commits. NotFound, naming the filter, if
  // nothing matches.
  Result<RetrySummary> RetryFailed(const std::string& stage, const std::string& key_prefix,
                                   const std::function<bool(const std::string&)>& output_exists);

  // Call once per loop iteration: refreshes the timestamp written into rows.
  void Tick();
  const std::string& now() const { return now_; }
  Db& db() { return *db_; }

 private:
  StateStore() = default;
  // Inserts jobs, their study membership and their input edges (OR IGNORE: idempotent).
  Status InsertJobs(int64_t study_id, const std::vector<proto::JobSpec>& jobs);
  // Writes the rows a result carries (metrics, artifacts, episodes, curves, perception).
  // Runs `write` inside a savepoint: kept on success, rolled back (only it) on error.
  template <typename F>
  Status AllOrNothing(F write);
  Status WriteResultRows(int64_t id, const std::string& key, const proto::JobResult& result);
  struct Statements;
  std::unique_ptr<Db> db_;
  std::unique_ptr<Statements> st_;
  int lock_fd_ = -1;
  bool in_transaction_ = false;
  std::string now_;
};

// "2026-12-12T13:45:01.123Z".
std::string NowIso();

}  // namespace vabs::results
