// The job table of a study: the DAG, each job's state, attempts and failures, the ready queue
// (longest remaining path first, scheduler.h), retries and blocked dependents, and the counts.
// Pure: no I/O and no clock; the rows a change needs are appended to an Actions (actions.h).
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <unordered_map>
#include <vector>

#include "coordinator/actions.h"
#include "coordinator/coordinator.h"
#include "coordinator/scheduler.h"
#include "results/state_store.h"
#include "shared/proto/job.pb.h"

namespace vabs::coordinator {

class AdaptiveSeeds;

// In memory per job: only what scheduling needs (the spec stays in the file until assigned).
struct Job {
  int64_t id = 0;  // jobs.id in the file
  std::string key;
  uint64_t seed = 0;
  double cost_s = 0.0;  // static estimate (cost_model.h), before calibration by its stage
  std::vector<uint32_t> inputs;
  std::vector<uint32_t> dependents;
  proto::JobKind kind = proto::JOB_KIND_UNSPECIFIED;
  int attempts = 0;
  int failures = 0;
  int waiting_inputs = 0;
  results::JobState state = results::JobState::kPending;
  uint8_t stage = 0;
};

// Not thread safe (the coordinator's loop). Jobs are named by their index, in plan order.
class JobTable {
 public:
  // `max_attempts`: failed or lost attempts before a job is failed. `adaptive` (may be null,
  // not owned) is told of every job that enters the DAG and every one that ends.
  JobTable(int max_attempts, AdaptiveSeeds* adaptive);

  // ---- building (the coordinator's start) ----
  // Room for the planned jobs; call first (the key index points into the table).
  void Reserve(size_t planned) { jobs_.reserve(planned); }
  // Appends a planned job, pending. Its inputs must have been added before it (plans are in
  // topological order), and Reserve must have made room for it; else a bug (asserted).
  uint32_t AddPlanned(const proto::JobSpec& spec, double cost_s);
  // The index of `key` while building (std::nullopt: not in the plan).
  std::optional<uint32_t> Find(std::string_view key) const;
  // The state of a job's row from the file (jobs.id, state, attempts, failures).
  void Restore(uint32_t i, const results::StoredJob& row);
  // A job found done in the artifact store before the study starts.
  void MarkImported(uint32_t i);
  // Ends building: settles readiness (one pass, plan order is topological), blocks the
  // pending dependents of failed jobs (MarkBlocked rows into `out`), builds the counts and the
  // priorities, and drops the key index.
  void FinishBuilding(Actions* out);

  // ---- running ----
  // True if a pending job is ready (drops stale queue entries).
  bool HasReady();
  // The next ready job (call after HasReady): the front of the ReadyQueue.
  uint32_t PopReady();
  // Job `i` goes out: running, its attempt number counted. Returns the attempt number.
  int Start(uint32_t i);
  // Job `i` is done (its result committed with this batch); `wall_s` calibrates its stage's
  // estimates. Its dependents whose inputs are all done become ready.
  void Complete(uint32_t i, double wall_s);
  // Ends an unsuccessful attempt: requeued (front of the queue) or, once the job has failed
  // max_attempts times or failed deterministically, failed along with its dependents.
  // Writes the attempt's end (and the blocked dependents) into `out`.
  void FailAttempt(uint32_t i, const results::Attempt& attempt, results::AttemptEnd end,
                   const std::string& error, bool deterministic, Actions* out);
  // A job the adaptive seeds added (its row from results::StateStore::AddJobs): inputs are found by
  // key among the jobs already in the table. Call UpdatePriorities after a batch of them.
  uint32_t AddGrown(const proto::JobSpec& spec, const results::StoredJob& row, double cost_s);
  // Ranks the ready jobs by their longest remaining path to a sink, with each job's static
  // estimate scaled by what the finished jobs of its stage took.
  void UpdatePriorities();

  // ---- reading ----
  const Job& job(uint32_t i) const { return jobs_[i]; }
  size_t size() const { return jobs_.size(); }
  const std::string& stage_name(uint8_t stage) const { return stage_names_[stage]; }
  const std::vector<std::string>& stage_names() const { return stage_names_; }
  const std::vector<StateCounts>& stage_counts() const { return stage_counts_; }
  const StateCounts& counts() const { return counts_; }
  int64_t imported() const { return imported_; }
  bool Finished() const { return counts_.pending == 0 && counts_.running == 0; }
  const ReadyQueue& ready() const { return ready_; }

 private:
  struct StageCost {  // measured and estimated seconds of a stage's finished jobs
    double measured_s = 0, estimated_s = 0;
    int64_t n = 0;
  };
  uint8_t StageOf(const std::string& name);
  void SetState(uint32_t i, results::JobState state);
  void Count(const Job& job, int delta);
  void BlockDependents(uint32_t failed, Actions* out);
  // Records job `i` failed because input `input` failed (the state is left to the caller).
  void Block(uint32_t i, uint32_t input, Actions* out);

  int max_attempts_;
  AdaptiveSeeds* adaptive_;
  std::vector<Job> jobs_;
  std::vector<std::string> stage_names_;
  std::vector<StateCounts> stage_counts_;
  std::vector<StageCost> stage_cost_;
  ReadyQueue ready_;
  StateCounts counts_;
  int64_t imported_ = 0;
  bool building_ = true;
  // Key -> index while building; the views point into jobs_[i].key, which stay put because
  // the planned jobs fit the reserved vector.
  std::unordered_map<std::string_view, uint32_t> index_;
};

}  // namespace vabs::coordinator
