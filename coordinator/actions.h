// What the coordinator's state machine (coordinator/dispatcher.h) asks its adapter to do: rows
// to write into the batch transaction and messages to send once it is committed. Like the
// `Ready` struct of etcd's raft package, it is plain data, so tests read it directly.
#pragma once

#include <cstdint>
#include <string>
#include <variant>
#include <vector>

#include "results/state_store.h"
#include "shared/proto/job.pb.h"
#include "shared/proto/protocol.pb.h"

namespace vabs::coordinator {

// results::StateStore::MarkRunning.
struct MarkRunningWrite {
  int64_t id = 0;
  int attempt = 0;
  std::string worker;
  std::string lease_token;
};

// results::StateStore::MarkStarted: the attempt began to run on its worker at `at` (its run start,
// for jobs.run_started_at and the attempt's work); a prefetched job waits queued until then.
struct MarkStartedWrite {
  int64_t id = 0;
  int attempt = 0;
  std::string at;
};

// results::StateStore::EndAttempt.
struct EndAttemptWrite {
  int64_t id = 0;
  std::string key;
  results::Attempt attempt;
  results::AttemptEnd end = results::AttemptEnd::kFailed;
  std::string error;
  bool final = false;
};

// results::StateStore::MarkBlocked.
struct MarkBlockedWrite {
  int64_t id = 0;
  std::string error;
};

// results::StateStore::UpsertWorker.
struct WorkerWrite {
  std::string id;
  std::string hostname;
  int threads = 1;
  std::string state;  // "idle", "lost", "dropped", "gone"
  int64_t jobs_done = 0;
};

// An accepted PROGRESS: the adapter batches these (results::StateStore::WriteProgress) so that
// progress never costs a commit of its own.
struct ProgressWrite {
  int64_t id = 0;
  std::string key;
  results::ProgressRow row;
};

using StoreWrite = std::variant<MarkRunningWrite, MarkStartedWrite, EndAttemptWrite,
                                MarkBlockedWrite, WorkerWrite, ProgressWrite>;

// A message for the peer with ROUTER identity `identity`, sent after the commit.
struct Send {
  std::string identity;
  proto::Envelope message;
};

// Refused input, counted in protocol_events and logged (the first few of each kind).
struct ProtocolEvent {
  std::string kind;  // "stale_result", "bad_progress", ...
  std::string detail;
};

// In the order they were decided: writes go into the transaction in this order, and sends
// leave in this order after its commit.
struct Actions {
  std::vector<StoreWrite> writes;
  std::vector<Send> sends;
  std::vector<ProtocolEvent> events;
  bool empty() const { return writes.empty() && sends.empty() && events.empty(); }
};

}  // namespace vabs::coordinator
