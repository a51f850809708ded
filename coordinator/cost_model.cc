// Units of work per job kind and the rates that turn them into seconds.
#include "coordinator/cost_model.h"

#include <algorithm>
#include <cmath>
#include <unordered_map>

#include "results/db.h"
#include "results/study_queries.h"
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

// Pixels against the 100x44 the static rates were measured at; 0 means the CILRS crop.
double PixelFactor(int width, int height) {
  if (width <= 0) width = 200;
  if (height <= 0) height = 88;
  return static_cast<double>(width) * height / (100.0 * 44.0);
}

std::string Configuration(const std::string& backbone, int width, int height) {
  return (backbone.empty() ? std::string("resnet_small") : backbone) + " " +
         std::to_string(width > 0 ? width : 200) + "x" + std::to_string(height > 0 ? height : 88);
}

}  // namespace

double PolicyCostFactor(const std::string& backbone, int width, int height) {
  const double net = backbone == "resnet18" ? 23.0 : backbone == "resnet34" ? 46.0 : 1.0;
  return net * PixelFactor(width, height);
}

double ThreadSpeedup(int threads) {
  if (threads <= 1) return 1.0;
  if (threads == 2) return 1.43;
  return 1.43 * std::sqrt(threads / 2.0);
}

JobWork WorkOf(const proto::JobSpec& spec, const WorkInput& input) {
  JobWork w;
  w.kind = GetJobKind(spec.kind()).name;
  switch (spec.kind()) {
    case proto::COLLECT:
      w.unit = "frame";
      w.units = static_cast<double>(spec.collect().frames()) *
                PixelFactor(spec.collect().image_width(), spec.collect().image_height());
      break;
    case proto::TRAIN_PERCEPTION:
      w.unit = "sample";
      w.units = static_cast<double>(spec.train_perception().perception().iterations()) *
                std::max(1, spec.train_perception().perception().batch()) *
                PixelFactor(input.width, input.height);
      break;
    case proto::ABSTRACT:
      w.unit = "frame";
      w.units = input.frames * PixelFactor(input.width, input.height);
      break;
    case proto::TRAIN_POLICY:
      w.unit = "sample";
      w.units = static_cast<double>(spec.train_policy().policy().iterations()) *
                std::max(1, spec.train_policy().policy().batch()) *
                PolicyCostFactor(spec.train_policy().policy().backbone(), input.width,
                                 input.height);
      break;
    case proto::EVALUATE:
      w.unit = "episode step";
      // Rendering scales with the pixels, the policy with its backbone too: a third of a small
      // net's step is the renderer (docs/benchmarks.md).
      w.units = static_cast<double>(spec.evaluate().routes()) * spec.evaluate().weathers_size() *
                StepsPerEpisode(spec.evaluate().density()) *
                (PixelFactor(input.width, input.height) / 3.0 +
                 2.0 * PolicyCostFactor(input.backbone, input.width, input.height) / 3.0);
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

namespace {

// What each job of a plan reads (inputs before dependents): the frames and image size of the
// largest collect set upstream (an abstract job's control set), passed on by abstract and
// train_perception, and the backbone of the policy it evaluates (its first input).
std::vector<WorkInput> InputsOfPlan(const std::vector<proto::JobSpec>& jobs) {
  std::unordered_map<std::string, WorkInput> outputs;  // job key -> what its output carries
  std::vector<WorkInput> inputs;
  inputs.reserve(jobs.size());
  for (const auto& job : jobs) {
    WorkInput input;
    bool first = true;
    for (const auto& in : job.input_keys()) {
      auto it = outputs.find(in);
      if (it == outputs.end()) continue;
      if (first) input.backbone = it->second.backbone;
      if (first || it->second.frames > input.frames) {
        input.frames = it->second.frames;
        input.width = it->second.width;
        input.height = it->second.height;
      }
      first = false;
    }
    WorkInput output = input;
    if (job.kind() == proto::COLLECT) {
      output.frames = job.collect().frames();
      output.width = job.collect().image_width() > 0 ? job.collect().image_width() : 200;
      output.height = job.collect().image_height() > 0 ? job.collect().image_height() : 88;
    } else if (job.kind() == proto::TRAIN_POLICY) {
      const std::string& backbone = job.train_policy().policy().backbone();
      output.backbone = backbone.empty() ? "resnet_small" : backbone;
    }
    outputs[job.key()] = output;
    inputs.push_back(input);
  }
  return inputs;
}

}  // namespace

std::vector<JobWork> WorkOfPlan(const std::vector<proto::JobSpec>& jobs) {
  const std::vector<WorkInput> inputs = InputsOfPlan(jobs);
  std::vector<JobWork> out;
  out.reserve(jobs.size());
  for (size_t i = 0; i < jobs.size(); ++i) out.push_back(WorkOf(jobs[i], inputs[i]));
  return out;
}

std::vector<std::string> PolicyConfigurations(const std::vector<proto::JobSpec>& jobs) {
  const std::vector<WorkInput> inputs = InputsOfPlan(jobs);
  std::vector<std::string> out;
  for (size_t i = 0; i < jobs.size(); ++i) {
    if (jobs[i].kind() != proto::TRAIN_POLICY) continue;
    const std::string c = Configuration(jobs[i].train_policy().policy().backbone(),
                                        inputs[i].width, inputs[i].height);
    if (std::find(out.begin(), out.end(), c) == out.end()) out.push_back(c);
  }
  return out;
}

Rate StaticRate(const std::string& kind) {
  // Per unit, one worker thread, the 2-core development machine (docs/benchmarks.md).
  static const std::map<std::string, Rate> kRates = {
      {"collect",
       {1.0e-3,
        "estimate: 3 cameras at bench render's ~3,490 frames/s plus simulation and shard "
        "writing (per 100x44 frame)"}},
      {"train_perception",
       {3.0e-3, "estimate: quick-study runs trained ~330 samples/s at 100x44 on one thread"}},
      {"abstract",
       {1.3e-3, "estimate: quick-study runs labelled 72,000 frames at 100x44 in 64-114 s"}},
      {"train_policy",
       {1.8e-3,
        "estimate: small CILRS ResNet (resnet_small) at 100x44, ~550 samples/s on one thread "
        "(bench train, quick study); x23 for resnet18, x46 for resnet34, x pixels / (100x44)"}},
      {"evaluate",
       {0.6e-3, "estimate: ~1,700 batched steps/s (bench eval, resnet_small 100x44; render a "
                "third, the policy two thirds, scaled by pixels and backbone)"}},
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

Result<std::map<std::string, Rate>> MeasuredRates(results::Db& db,
                                                  std::vector<std::string>* configurations) {
  // Every spec of the file (abstract jobs need their input's frames), in plan order.
  VABS_ASSIGN_OR_RETURN(std::vector<results::JobRun> runs, results::ReadJobRuns(db));
  std::vector<proto::JobSpec> specs;
  std::vector<std::pair<bool, double>> ran;
  for (const results::JobRun& run : runs) {
    proto::JobSpec spec;
    if (!spec.ParseFromString(run.spec)) {
      return Status::Corruption(db.path() + ": a stored job spec (jobs.id order " +
                                std::to_string(specs.size() + 1) + ") does not parse");
    }
    specs.push_back(std::move(spec));
    ran.emplace_back(run.ran, run.wall_s);
  }
  const std::vector<JobWork> work = WorkOfPlan(specs);
  if (configurations != nullptr) *configurations = PolicyConfigurations(specs);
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
