// The job contract: every job kind is a pure function of its spec and its input artifacts
// (docs/design.md). The worker calls RunJob; a kind never sees sockets or the database.
#pragma once

#include <atomic>
#include <functional>
#include <string>
#include <vector>

#include "shared/proto/job.pb.h"
#include "shared/status.h"

namespace vabs::jobs {

// glibc malloc settings of every process that runs the learning jobs (set when a job first
// sets its compute threads; jobs/models/torch_util.cc says why): blocks below this many bytes
// come from the heap, this much freed heap stays mapped, and a heap grows by this much more
// than it is asked for.
inline constexpr long kTensorMmapThreshold = 32L << 20;
inline constexpr long kTensorTrimThreshold = 1L << 30;
inline constexpr long kTensorTopPad = 256L << 20;

struct ProgressUpdate {
  int64_t step = 0;
  int64_t total_steps = 0;
  double loss = 0.0;
  double eta_s = 0.0;
  double samples_per_s = 0.0;  // training samples (images) per second; 0: not measured
};

// What the runner gives a job. Owned by the caller, valid for the duration of RunJob.
struct JobContext {
  // Artifact store root; the job writes its outputs under output_dir (a temp folder the runner
  // renames to <store_root>/<key> once the job succeeds) and reads inputs from
  // <store_root>/<input key>/.
  std::string store_root;
  std::string output_dir;
  int threads = 1;                               // compute threads this job may use
  std::string device = "cpu";                    // torch device of the training jobs ("cuda:0")
  const std::atomic<bool>* cancelled = nullptr;  // set on SIGTERM: stop soon, return Cancelled
  std::function<void(const ProgressUpdate&)> progress;  // may be empty; thread safe to call

  bool IsCancelled() const { return cancelled != nullptr && cancelled->load(); }
  void Report(const ProgressUpdate& p) const {
    if (progress) progress(p);
  }
};

// Runs one job. On success returns a JobResult with ok = true, the applied seed, the code
// version, the digest of its output and whatever rows it produced. A deterministic failure
// (bad params, NaN loss) returns a JobResult with ok = false and failure = DETERMINISTIC; a
// Cancelled status means the job was interrupted and should be handed back. Never throws:
// exceptions from libraries are caught and turned into failed results.
Result<proto::JobResult> RunJob(const proto::JobSpec& spec, const JobContext& context);

// OK if this build can compute on `device` ("cpu", "cuda", "cuda:1"); otherwise
// InvalidArgument (a malformed name) or FailedPrecondition (no CUDA in this libtorch) saying
// how to fix it. Workers check their --device once at start.
Status CheckComputeDevice(const std::string& device);

// Names of the kinds this build can run (the worker's READY capabilities).
std::vector<std::string> Capabilities();

}  // namespace vabs::jobs
