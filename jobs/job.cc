// Dispatch of job kinds. The test kinds (noop, sleep, fail, crash, hash_chain) exercise the
// orchestrator; the study's kinds (collect, train_perception, abstract, train_policy,
// evaluate) live one per file (jobs/kinds.h).
#include "jobs/job.h"

#include <filesystem>

#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <thread>

#include "shared/artifact_store.h"
#include "shared/hash.h"
#include "shared/job_kinds.h"
#include "jobs/kinds.h"
#include "shared/version.h"

namespace vabs::jobs {
namespace {

// The digests of a job's inputs, in key order: a test kind's output depends on them, as a
// real kind's output depends on its input artifacts. Without a store the keys stand in.
Result<std::vector<std::string>> InputDigests(const proto::JobSpec& spec,
                                              const JobContext& context) {
  std::vector<std::string> keys(spec.input_keys().begin(), spec.input_keys().end());
  std::sort(keys.begin(), keys.end());
  if (context.store_root.empty()) return keys;
  const ArtifactStore store(context.store_root);
  std::vector<std::string> digests;
  for (const auto& key : keys) {
    auto input = store.Load(key);
    if (!input.ok()) {
      return Status::Unavailable("input " + key.substr(0, 12) + " of job " +
                                 spec.key().substr(0, 12) + ": " + input.status().message());
    }
    digests.push_back(input->digest());
  }
  return digests;
}

// sha256(kind, seed, input digests), then `iterations` more rounds of sha256.
std::string ChainDigest(const proto::JobSpec& spec, const std::vector<std::string>& inputs,
                        uint64_t iterations) {
  Sha256 h;
  h.Update(GetJobKind(spec.kind()).name);
  h.UpdateU64(spec.seed());
  for (const auto& d : inputs) h.Update(d);
  auto digest = h.Digest();
  for (uint64_t i = 0; i < iterations; ++i) {
    Sha256 round;
    round.Update(digest.data(), digest.size());
    digest = round.Digest();
  }
  return ToHex(digest.data(), digest.size());
}

proto::JobResult Started(const proto::JobSpec& spec) {
  proto::JobResult r;
  r.set_key(spec.key());
  r.set_applied_seed(spec.seed());
  r.set_code_version(CodeVersion());
  return r;
}

// A study kind, with its library exceptions and corrupt-input statuses turned into results.
Result<proto::JobResult> RunStudyKind(const proto::JobSpec& spec, const JobContext& context) {
  Result<proto::JobResult> r = Status::Internal("not run");
  try {
    switch (spec.kind()) {
      case proto::COLLECT:
        r = RunCollect(spec, context);
        break;
      case proto::TRAIN_PERCEPTION:
        r = RunTrainPerception(spec, context);
        break;
      case proto::ABSTRACT:
        r = RunAbstract(spec, context);
        break;
      case proto::TRAIN_POLICY:
        r = RunTrainPolicy(spec, context);
        break;
      case proto::EVALUATE:
        r = RunEvaluate(spec, context);
        break;
      default:
        VABS_CHECK(false);
    }
  } catch (const std::exception& e) {
    std::string what = e.what();
    if (what.size() > 400) what = what.substr(0, 400) + "…";
    return Status::Internal(std::string(GetJobKind(spec.kind()).name) + " threw: " + what);
  }
  // A corrupt input or a bad parameter fails the same way on every attempt.
  if (!r.ok() && (r.status().code() == StatusCode::kCorruption ||
                  r.status().code() == StatusCode::kInvalidArgument)) {
    return Deterministic(StartResult(spec), r.status().ToString());
  }
  return r;
}

}  // namespace

proto::JobResult StartResult(const proto::JobSpec& spec) { return Started(spec); }

proto::JobResult Deterministic(proto::JobResult r, const std::string& error) {
  r.set_ok(false);
  r.set_failure(proto::DETERMINISTIC);
  r.set_error(error);
  return r;
}

std::string InputDir(const JobContext& context, const std::string& key) {
  return context.store_root + "/" + key;
}

Result<std::string> InputWithFile(const proto::JobSpec& spec, const JobContext& context,
                                  const std::string& file) {
  for (const auto& key : spec.input_keys()) {
    const std::string dir = InputDir(context, key);
    std::error_code ec;
    if (std::filesystem::exists(dir + "/" + file, ec)) return dir;
  }
  return Status::Unavailable("job " + spec.key().substr(0, 12) + " (" +
                             GetJobKind(spec.kind()).name + "): no input holds " + file +
                             " under " + context.store_root +
                             " (is the store shared with the coordinator's other workers?)");
}

Result<proto::JobResult> RunJob(const proto::JobSpec& spec, const JobContext& context) {
  const auto start = std::chrono::steady_clock::now();
  proto::JobResult result = Started(spec);
  switch (spec.kind()) {
    case proto::NOOP:
      result.set_ok(true);
      break;
    case proto::CRASH:
      // Stands in for a job that takes its process down (segfault, OOM kill).
      std::abort();
    case proto::FAIL:
      result.set_ok(false);
      result.set_failure(proto::DETERMINISTIC);
      result.set_error(spec.fail().message().empty() ? "fail job: failing as asked"
                                                     : spec.fail().message());
      break;
    case proto::SLEEP: {
      const auto until = start + std::chrono::milliseconds(spec.sleep().ms());
      const int64_t total = std::max<int64_t>(1, spec.sleep().ms());
      while (std::chrono::steady_clock::now() < until) {
        if (context.IsCancelled()) return Status::Cancelled("sleep job cancelled");
        std::this_thread::sleep_for(std::chrono::milliseconds(
            std::min<int64_t>(20, std::max<int64_t>(1, spec.sleep().ms() / 10))));
        const auto done_ms = std::chrono::duration_cast<std::chrono::milliseconds>(
                                 std::chrono::steady_clock::now() - start)
                                 .count();
        context.Report({std::min<int64_t>(done_ms, total), total, 0.0,
                        std::max<double>(0.0, (total - done_ms) / 1000.0)});
      }
      VABS_ASSIGN_OR_RETURN(auto inputs, InputDigests(spec, context));
      result.set_digest(ChainDigest(spec, inputs, 0));
      result.set_ok(true);
      break;
    }
    case proto::HASH_CHAIN: {
      VABS_ASSIGN_OR_RETURN(auto inputs, InputDigests(spec, context));
      // Run in slices so a cancel is noticed and progress is reported.
      const uint64_t n = spec.hash_chain().iterations();
      const uint64_t slice = std::max<uint64_t>(1, n / 20);
      std::string digest = ChainDigest(spec, inputs, 0);
      for (uint64_t done = 0; done < n;) {
        if (context.IsCancelled()) return Status::Cancelled("hash_chain job cancelled");
        const uint64_t step = std::min(slice, n - done);
        Sha256 h;
        h.Update(digest);
        digest = ChainDigest(spec, {h.HexDigest()}, step);
        done += step;
        context.Report({static_cast<int64_t>(done), static_cast<int64_t>(n), 0.0, 0.0});
      }
      result.set_digest(digest);
      auto* m = result.add_metrics();
      m->set_name("iterations");
      m->set_value(static_cast<double>(n));
      result.set_ok(true);
      break;
    }
    case proto::COLLECT:
    case proto::TRAIN_PERCEPTION:
    case proto::ABSTRACT:
    case proto::TRAIN_POLICY:
    case proto::EVALUATE: {
      VABS_ASSIGN_OR_RETURN(result, RunStudyKind(spec, context));
      break;
    }
    default:
      result.set_ok(false);
      result.set_failure(proto::DETERMINISTIC);
      result.set_error(std::string("job kind ") + GetJobKind(spec.kind()).name +
                       " is not known to this worker (code version " + CodeVersion() + ")");
      break;
  }
  result.set_wall_s(
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
  return result;
}

std::vector<std::string> Capabilities() {
  return {"noop",    "sleep",           "fail",     "crash",        "hash_chain",
          "collect", "train_perception", "abstract", "train_policy", "evaluate"};
}

}  // namespace vabs::jobs
