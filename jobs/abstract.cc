// abstract: the variant's visual abstraction of the whole control set, computed once so that
// every training seed of the variant shares it (docs/design.md). Privileged: the ground-truth
// labels through the class reduction. Standard / Hybrid: the trained perception model's output
// on the RGB images. Output: `abstraction/` (a dataset of reduced label maps with the
// measurements and clean controls) and `abstraction/abstraction.json` (what the policy will see).
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <map>
#include <fstream>
#include <nlohmann/json.hpp>

#include "jobs/dataset/annotation.h"
#include "jobs/dataset/shard.h"
#include "jobs/kinds.h"
#include "jobs/models/perception.h"
#include "jobs/models/perception_metrics.h"
#include "jobs/models/photometric.h"
#include "shared/rng.h"

namespace vabs::jobs {
namespace {

namespace fs = std::filesystem;

constexpr size_t kChunk = 64;  // frames a forward pass of the perception model

// The perception model's labels of `samples` (their RGB augmented first when `photometric`:
// one draw per frame, from the job seed and the frame's place `first + i` in the set).
Status PredictLabels(PerceptionModel& model, bool photometric, uint64_t seed,
                     const DatasetFormat& format, int64_t first, std::vector<Sample>& samples,
                     std::vector<float>* scratch, std::vector<std::vector<uint8_t>>* predicted) {
  for (size_t from = 0; from < samples.size(); from += kChunk) {
    std::vector<const uint8_t*> rgb;
    for (size_t i = from; i < std::min(samples.size(), from + kChunk); ++i) {
      if (photometric) {
        Rng rng(DeriveSeed(seed, static_cast<uint64_t>(first + i)));
        AugmentRgb8(DrawPhotometric(rng), format.width, format.height, &samples[i].rgb, scratch);
      }
      rgb.push_back(samples[i].rgb.data());
    }
    std::vector<std::vector<uint8_t>> out;
    VABS_RETURN_IF_ERROR(model.Abstract(rgb, &out));
    for (auto& o : out) predicted->push_back(std::move(o));
  }
  return Status::Ok();
}

const char* CameraPrefix(CameraSlot c) {
  return c == CameraSlot::kLeft    ? "control/camera_left"
         : c == CameraSlot::kRight ? "control/camera_right"
                                   : "control/camera_centre";
}

Status WriteAbstractionJson(const std::string& out_dir, const nlohmann::json& info) {
  std::ofstream out(out_dir + "/abstraction.json");
  out << info.dump(1) << "\n";
  if (!out) return Status::Unavailable("cannot write " + out_dir + "/abstraction.json");
  return Status::Ok();
}

// Per-class IoU and mIoU of each tally (a class that never occurs has no IoU).
void AddFidelityMetrics(const std::map<std::string, ConfusionMatrix>& fidelity,
                        proto::ClassSet classes, proto::JobResult* result) {
  const auto names = ClassNames(classes);
  auto add = [&](const std::string& name, double value) {
    if (std::isnan(value)) return;
    auto* pm = result->add_perception();
    pm->set_name(name);
    pm->set_value(value);
  };
  for (const auto& [prefix, cm] : fidelity) {
    for (int c = 0; c < ClassCount(classes); ++c) add(prefix + "/iou/" + names[c], cm.IoU(c));
    add(prefix + "/miou", cm.MeanIoU());
  }
}

// Writes the abstraction of one dataset: every sample's labels reduced to the class set, or
// replaced by the perception model's when there is one, with the RGB and boxes dropped.
struct AbstractionPass {
  const proto::JobSpec& spec;
  const JobContext& context;
  proto::ClassSet classes;
  PerceptionModel* model;  // null: privileged

  // The samples written. `first` numbers the samples for the photometric draws; `fidelity`
  // (may be null) tallies the model's labels against the ground truth, pooled and per camera.
  Result<int64_t> Run(const DatasetReader& reader, const std::string& out_dir, int64_t first,
                      std::map<std::string, ConfusionMatrix>* fidelity) const {
    DatasetFormat format = reader.format();
    format.has_rgb = false;
    format.has_labels = true;
    format.labels_kind = "reduced:" + std::to_string(ClassCount(classes));
    DatasetWriter writer(out_dir, format);
    const auto table = ClassReduction(classes);
    const int k = ClassCount(classes);
    auto tally = [&](const std::string& prefix) -> ConfusionMatrix& {
      return fidelity->try_emplace(prefix, k).first->second;
    };
    int64_t done = 0;
    std::vector<float> scratch;
    for (int shard = 0; shard < reader.num_shards(); ++shard) {
      if (context.IsCancelled()) return Status::Cancelled("abstract cancelled");
      auto samples_or = reader.ReadShard(shard);
      // Any damage to an input shard is for good: Corruption, which the job does not retry.
      if (!samples_or.ok()) return Status::Corruption(samples_or.status().ToString());
      auto& samples = *samples_or;
      std::vector<std::vector<uint8_t>> predicted;
      if (model) {
        VABS_RETURN_IF_ERROR(PredictLabels(*model, spec.abstract().photometric(), spec.seed(),
                                           reader.format(), first + done, samples, &scratch,
                                           &predicted));
      }
      for (size_t i = 0; i < samples.size(); ++i) {
        Sample s = std::move(samples[i]);
        s.rgb.clear();
        s.boxes.clear();
        ReduceLabels(table, &s.labels);
        if (model) {
          if (fidelity) {
            tally("control").Add(s.labels.data(), predicted[i].data(), s.labels.size());
            tally(CameraPrefix(s.camera))
                .Add(s.labels.data(), predicted[i].data(), s.labels.size());
          }
          s.labels = std::move(predicted[i]);
        }
        VABS_RETURN_IF_ERROR(writer.Add(std::move(s)));
        ++done;
      }
      context.Report({first + done, first + reader.num_samples(), 0.0, 0.0});
    }
    VABS_RETURN_IF_ERROR(writer.Finish());
    return done;
  }
};

}  // namespace

Result<proto::JobResult> RunAbstract(const proto::JobSpec& spec, const JobContext& context) {
  proto::JobResult result = StartResult(spec);
  const auto& v = spec.abstract().variant();
  if (!(v.has_privileged() || v.has_standard() || v.has_hybrid())) {
    return Deterministic(result, "abstract: variant " + v.name() + " has no abstraction to apply");
  }
  VABS_ASSIGN_OR_RETURN(const std::string control_dir,
                        InputWithFile(spec, context, "control/index.json"));
  auto reader_or = DatasetReader::Open(control_dir + "/control");
  if (!reader_or.ok()) return Deterministic(result, reader_or.status().ToString());
  const DatasetReader& reader = *reader_or;

  nlohmann::json info;
  proto::ClassSet classes = proto::SIX;
  std::unique_ptr<PerceptionModel> model;
  if (v.has_privileged()) {
    classes = v.privileged().classes();
    info = {{"kind", "privileged"}, {"perception_model", ""}};
  } else {
    classes = v.has_standard() ? v.standard().classes() : proto::SIX;
    // The job's threads, whatever ran before it in this process: left at torch's default,
    // inference took every core (OpenBLAS's pool spinning beside it), and the labels depended
    // on the jobs the worker had run.
    SetComputeThreads(context.threads);
    VABS_ASSIGN_OR_RETURN(const std::string model_dir,
                          InputWithFile(spec, context, "perception.ckpt"));
    auto model_or = PerceptionModel::Load(model_dir + "/perception.ckpt");
    if (!model_or.ok()) return Deterministic(result, model_or.status().ToString());
    model = std::move(model_or).value();
    if (model->width() != reader.format().width || model->height() != reader.format().height ||
        model->num_classes() != ClassCount(classes)) {
      return Deterministic(result, "abstract: the perception model (" +
                                       std::to_string(model->width()) + "×" +
                                       std::to_string(model->height()) + ", " +
                                       std::to_string(model->num_classes()) +
                                       " classes) does not fit the control set or the variant");
    }
    const std::string key = std::filesystem::path(model_dir).filename().string();
    info = {{"kind", v.has_standard() ? "standard" : "hybrid"},
            {"perception_model", key + "/perception.ckpt"}};
  }
  info["classes"] = static_cast<int>(classes);

  // The control set, then the waits beside it (collect's control_waits/, for the target-speed
  // head of a speed-control policy) when the collection has them.
  const std::string out_dir = context.output_dir + "/abstraction";
  std::map<std::string, ConfusionMatrix> fidelity;
  AbstractionPass pass{spec, context, classes, model.get()};
  // A damaged input shard fails the job for good; anything else (cancelled, I/O) is retried.
  auto failed = [&](const Status& s) -> Result<proto::JobResult> {
    if (s.code() == StatusCode::kCorruption) return Deterministic(result, s.message());
    return s;
  };
  const auto done = pass.Run(reader, out_dir, 0, &fidelity);
  if (!done.ok()) return failed(done.status());
  int64_t waits = -1;
  if (fs::exists(control_dir + "/control_waits/index.json")) {
    auto waits_reader = DatasetReader::Open(control_dir + "/control_waits");
    if (!waits_reader.ok()) return Deterministic(result, waits_reader.status().ToString());
    // Photometric draws after the control set's (their places continue its numbering).
    const auto n = pass.Run(*waits_reader, context.output_dir + "/abstraction_waits",
                            reader.num_samples(), nullptr);
    if (!n.ok()) return failed(n.status());
    waits = *n;
  }
  VABS_RETURN_IF_ERROR(WriteAbstractionJson(out_dir, info));
  auto* m = result.add_metrics();
  m->set_name("samples");
  m->set_value(static_cast<double>(*done));
  if (waits >= 0) {
    m = result.add_metrics();
    m->set_name("wait_samples");
    m->set_value(static_cast<double>(waits));
  }
  AddFidelityMetrics(fidelity, classes, &result);
  result.set_ok(true);
  return result;
}

}  // namespace vabs::jobs
