// The coordinator (docs/design.md): serves a study's job DAG to workers over a ZeroMQ ROUTER
// socket, with leases, heartbeats, retries and the study's durable state in SQLite.
// The loop reads top to bottom in coordinator.cc (Impl::Run); Paranoid Pirate on the wire.
#pragma once

#include <atomic>
#include <chrono>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "shared/proto/job.pb.h"
#include "shared/status.h"

namespace vabs::coordinator {

// Jobs of one state, overall or of one stage.
struct StateCounts {
  int64_t pending = 0;
  int64_t running = 0;
  int64_t done = 0;
  int64_t failed = 0;
  int64_t total() const { return pending + running + done + failed; }
};

// A job its worker runs now, with the latest PROGRESS its lease holder sent.
struct RunningJob {
  std::string key;
  std::string stage;
  std::string variant;         // "" if the job has none
  int64_t training_seed = -1;  // -1: none
  std::string worker;
  int attempt = 0;
  bool has_progress = false;  // false until the first accepted PROGRESS of this attempt
  int64_t step = 0;
  int64_t total_steps = 0;
  double loss = 0.0;           // 0: the kind reports no loss
  double samples_per_s = 0.0;  // 0: the kind measures no throughput
  double eta_s = 0.0;
  double age_s = 0.0;  // seconds since the update arrived
};

// Where a study stands: what the progress bar, `vabs status` and the dashboard show.
struct Snapshot {
  std::string study;
  StateCounts jobs;
  std::map<std::string, StateCounts> by_stage;
  int64_t imported = 0;  // done without running: found in the artifact store
  int64_t workers_alive = 0;
  int64_t protocol_errors = 0;  // refused frames (garbage, bad version, stale results)
  int64_t peers_banned = 0;     // identities dropped for sending too many malformed frames
  bool curve = false;           // CURVE on: the counts below are live
  int64_t curve_accepted = 0;   // handshakes of allowed worker keys
  int64_t curve_refused = 0;    // ZAP refusals (unknown key, or no CURVE)
  int64_t handshake_failures = 0;  // failed before ZAP (no CURVE, wrong server key, garbage)
  double jobs_per_s = 0.0;      // CompletionRate: the last few seconds, else this run
  double eta_s = -1.0;          // -1 while unknown
  double elapsed_s = 0.0;
  bool finished = false;
  bool stopping = false;  // stop was set: waiting for the workers' RELEASE
  std::vector<RunningJob> running;  // jobs started on their workers (not queued), plan order
  int64_t queued = 0;  // of jobs.running: leased to a worker, waiting behind its running job
};

// Jobs finished per second for the progress line and the ETA: over the last few seconds, or,
// when no job finished in that window (long jobs), since this run started; 0 before the run
// has finished any job.
double CompletionRate(int64_t done_in_window, double window_s, int64_t done_in_run, double run_s);

struct CoordinatorOptions {
  std::string db_path;
  std::string store_root;  // artifact store; empty = none (no reuse, no artifacts)
  std::string bind = "tcp://127.0.0.1:*";
  // CURVE (both or neither): the coordinator's secret key file and the allow-list of worker
  // public keys. Empty: plain TCP (loopback, or a network the operator trusts).
  std::string curve_secret_path;
  std::string allow_list_path;
  // A peer that sends this many malformed frames (bad framing, garbage, wrong protocol
  // version) is dropped: its leases requeued, its frames ignored for ban_duration.
  int max_bad_frames = 32;
  std::chrono::milliseconds ban_duration{60000};
  // Well-formed messages (READY, HEARTBEAT, PROGRESS, RELEASE) a peer may send per second
  // before each further one counts as a malformed frame; 0: 20 + 4 per heartbeat interval.
  int max_messages_per_s = 0;
  std::chrono::milliseconds heartbeat_interval{1000};
  int liveness = 3;  // heartbeats missed before a worker is lost
  // How long a lease restored from the file after a restart waits for its worker to name it:
  // longer than a worker's longest reconnect backoff plus its liveness. 0: 32 s + twice the
  // liveness window. A worker that sends READY or a heartbeat without the lease frees it at once.
  std::chrono::milliseconds resume_grace{0};
  // Jobs queued on a worker beyond the one it runs, so the next one is there when one ends
  // (hides the round trip of short jobs). A queue slot is filled only when no idle worker
  // waits, and a queued job is asked back when a worker goes idle with nothing ready.
  int prefetch = 1;
  // After the study ends, keep answering for this long: a late worker is told "study over"
  // (and exits 0) instead of retrying against a closed port.
  std::chrono::milliseconds linger{0};
  // When `stop` is set while workers hold jobs, wait up to this long for their RELEASE (local
  // mode stops its workers too), so a stopped job is a preemption, not a lost attempt.
  std::chrono::milliseconds stop_drain{0};
  // Longest a state change waits for its commit (and its reply for the commit). 0 commits
  // whenever the socket is drained, which batches by itself under load (measured better than
  // a fixed window at low prefetch on 2 cores).
  std::chrono::microseconds commit_window{0};
  std::chrono::milliseconds tick_interval{250};
  // Called on the loop thread every tick_interval, and once at the end.
  std::function<void(const Snapshot&)> on_tick;
  // Set from another thread or a signal handler to stop serving (Run returns Cancelled).
  const std::atomic<bool>* stop = nullptr;
  // Set (SIGHUP) to re-read the CURVE allow-list file; the loop clears it.
  std::atomic<bool>* reload = nullptr;
};

// What to run: a planned study (coordinator/study_plan.h) or a benchmark plan.
struct StudyInput {
  std::string name;
  uint64_t seed = 0;
  std::string spec_text;             // stored in the file; a restart must bring the same text
  std::vector<proto::JobSpec> jobs;  // inputs before dependents
  int max_attempts = 3;              // failed or lost attempts before a job is failed
  // The planned spec; with spec.seeds set, the coordinator adds training seeds as results
  // arrive (coordinator/adaptive_seeds.h). Empty for benchmark plans.
  proto::StudySpec spec;
  int64_t max_job_s = 0;             // longest attempt; 0: DefaultMaxJobSeconds of the kind
};

// Not thread safe except snapshot(). One per study file at a time (flock, see results::StateStore).
class Coordinator {
 public:
  // Opens the study file (FailedPrecondition if another coordinator holds it), registers the
  // study, resumes from its rows, imports results found in the artifact store, and binds the
  // socket (Unavailable naming the address on failure; with CURVE, NotFound / Corruption
  // naming a bad key or allow-list file).
  static Result<std::unique_ptr<Coordinator>> Create(CoordinatorOptions options, StudyInput study);
  ~Coordinator();

  // The bound endpoint, with the real port ("tcp://127.0.0.1:40123").
  std::string endpoint() const;
  // Serves until every job is done or failed (then tells the workers to shut down and returns
  // OK), or until options.stop is set (Cancelled; the file resumes on the next start).
  Status Run();
  // Thread safe: the latest state (refreshed every tick).
  Snapshot snapshot() const;
  // Peak resident memory of this process (its own, not inherited from its parent), MiB.
  static double PeakRssMb();

 private:
  struct Impl;
  explicit Coordinator(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace vabs::coordinator
