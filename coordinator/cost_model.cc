// Units of work per job kind and the rates that turn them into seconds.
#include "coordinator/cost_model.h"

#include <unordered_map>

#include "results/db.h"
#include "shared/job_kinds.h"

namespace vabs::coordinator {
namespace {

// The expert's mean NoCrash episode length on Town02 (docs/benchmarks.md); agents that time out take
// longer, so these are a floor for a learned policy.
double StepsPerEpisode(proto::Density density) {
  switch (density) {
    case proto::EMPTY:
      return 865;
    case proto::REGULAR:
      return 1020;
    case proto::DENSE:
      return 1922;
    default:
      return 1269;  // their mean
  }
}

double PixelsRelativeToCilrsCrop(int width, int height) {
  if (width <= 0 || height <= 0) return 1.0;
  return static_cast<double>(width) * height / (200.0 * 88.0);
}

}  // namespace

JobWork WorkOf(const proto::JobSpec& spec, double input_frames) {
  JobWork w;
  w.kind = GetJobKind(spec.kind()).name;
  switch (spec.kind()) {
    case proto::COLLECT:
      w.unit = "frame";
      w.units = static_cast<double>(spec.collect().frames()) *
                PixelsRelativeToCilrsCrop(spec.collect().image_width(),
                                          spec.collect().image_height());
      break;
    case proto::TRAIN_PERCEPTION:
      w.unit = "sample";
      w.units = static_cast<double>(spec.train_perception().perception().iterations()) *
                std::max(1, spec.train_perception().perception().batch());
      break;
    case proto::ABSTRACT:
      w.unit = "frame";
      w.units = input_frames;
      break;
    case proto::TRAIN_POLICY:
      w.unit = "sample";
      w.units = static_cast<double>(spec.train_policy().policy().iterations()) *
                std::max(1, spec.train_policy().policy().batch());
      break;
    case proto::EVALUATE:
      w.unit = "episode step";
      w.units = static_cast<double>(spec.evaluate().routes()) * spec.evaluate().weathers_size() *
                StepsPerEpisode(spec.evaluate().density());
      break;
    case proto::SLEEP:
      w.unit = "ms";
      w.units = static_cast<double>(spec.sleep().ms());
      break;
    case proto::HASH_CHAIN:
      w.unit = "hash";
      w.units = static_cast<double>(spec.hash_chain().iterations());
      break;
    default:
      w.unit = "job";
      w.units = 1.0;
      break;
  }
  return w;
}

std::vector<JobWork> WorkOfPlan(const std::vector<proto::JobSpec>& jobs) {
  std::unordered_map<std::string, double> frames;  // collect key -> frames of its set
  std::vector<JobWork> out;
  out.reserve(jobs.size());
  for (const auto& job : jobs) {
    double input_frames = 0.0;
    for (const auto& in : job.input_keys()) {
      auto it = frames.find(in);
      if (it != frames.end()) input_frames = std::max(input_frames, it->second);
    }
    // The control set is the largest collect input of an abstract job.
    if (job.kind() == proto::COLLECT) frames[job.key()] = job.collect().frames();
    out.push_back(WorkOf(job, input_frames));
  }
  return out;
}

Rate StaticRate(const std::string& kind) {
  // Per unit, one worker thread, the 2-core development machine (docs/benchmarks.md).
  static const std::map<std::string, Rate> kRates = {
      {"collect",
       {1.0e-3,
        "estimate: 3 cameras at bench render's ~3,490 frames/s plus simulation and shard "
        "writing"}},
      {"train_perception",
       {5.4e-3, "estimate: twice the policy's 2.7 ms per sample (a segmentation decoder)"}},
      {"abstract",
       {3.3e-3, "estimate: 3 cameras x ~1.1 ms per image of batched inference"}},
      {"train_policy",
       {2.7e-3,
        "estimate: small CILRS ResNet, 369 samples/s at 200x88 on one thread (python3-torch, "
        "micro-batches, channels_last)"}},
      {"evaluate",
       {1.4e-3, "estimate: 0.3 ms render + 1.1 ms batched small CILRS inference per step"}},
      {"sleep", {1.0e-3, "exact: the job sleeps its ms"}},
      {"hash_chain", {4.0e-7, "estimate: one SHA-256 of 32 bytes per hash"}},
      {"noop", {2.0e-4, "estimate: one round trip through the coordinator"}},
      {"fail", {2.0e-4, "estimate: one round trip through the coordinator"}},
      {"crash", {2.0e-4, "estimate: one round trip through the coordinator"}},
  };
  auto it = kRates.find(kind);
  if (it == kRates.end()) return {0.0, "no estimate", false};
  return it->second;
}

double EstimateSeconds(const JobWork& work) {
  return work.units * StaticRate(work.kind).seconds_per_unit;
}

Result<std::map<std::string, Rate>> MeasuredRates(results::Db& db) {
  // Every spec of the file (abstract jobs need their input's frames), in plan order.
  VABS_ASSIGN_OR_RETURN(
      results::Statement q,
      db.Prepare("SELECT spec, state = 'done' AND coalesce(worker, '') != 'artifact-store',"
                 " coalesce(wall_s, 0) FROM jobs ORDER BY id"));
  std::vector<proto::JobSpec> specs;
  std::vector<std::pair<bool, double>> ran;
  while (true) {
    VABS_ASSIGN_OR_RETURN(bool row, q.Step());
    if (!row) break;
    proto::JobSpec spec;
    if (!spec.ParseFromString(q.ColumnBlob(0))) {
      return Status::Corruption(db.path() + ": a stored job spec (jobs.id order " +
                                std::to_string(specs.size() + 1) + ") does not parse");
    }
    specs.push_back(std::move(spec));
    ran.emplace_back(q.ColumnInt(1) != 0, q.ColumnDouble(2));
  }
  const std::vector<JobWork> work = WorkOfPlan(specs);
  std::map<std::string, std::pair<double, double>> sums;  // kind -> (seconds, units)
  std::map<std::string, int> jobs;
  for (size_t i = 0; i < specs.size(); ++i) {
    if (!ran[i].first || work[i].units <= 0) continue;
    sums[work[i].kind].first += ran[i].second;
    sums[work[i].kind].second += work[i].units;
    ++jobs[work[i].kind];
  }
  std::map<std::string, Rate> out;
  for (const auto& [kind, s] : sums) {
    out[kind] = {s.first / s.second,
                 "measured: " + std::to_string(jobs[kind]) + " jobs in " + db.path(), true};
  }
  return out;
}

}  // namespace vabs::coordinator
