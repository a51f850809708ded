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

  DatasetFormat format = reader.format();
  format.has_rgb = false;
  format.has_labels = true;
  format.labels_kind = "reduced:" + std::to_string(ClassCount(classes));
  const std::string out_dir = context.output_dir + "/abstraction";
  DatasetWriter writer(out_dir, format);
  const auto table = ClassReduction(classes);
  int64_t done = 0;
  std::vector<float> scratch;
  // Per-class IoU of the abstraction against the reduced ground truth on the control set itself,
  // pooled and per camera: what the policy will actually train on (not a held-out metric).
  const int k = ClassCount(classes);
  std::map<std::string, ConfusionMatrix> fidelity;
  auto tally = [&](const std::string& prefix) -> ConfusionMatrix& {
    return fidelity.try_emplace(prefix, k).first->second;
  };
  for (int shard = 0; shard < reader.num_shards(); ++shard) {
    if (context.IsCancelled()) return Status::Cancelled("abstract cancelled");
    auto samples_or = reader.ReadShard(shard);
    if (!samples_or.ok()) return Deterministic(result, samples_or.status().ToString());
    auto& samples = *samples_or;
    std::vector<std::vector<uint8_t>> predicted;
    if (model) {
      VABS_RETURN_IF_ERROR(PredictLabels(*model, spec.abstract().photometric(), spec.seed(),
                                         reader.format(), done, samples, &scratch, &predicted));
    }
    for (size_t i = 0; i < samples.size(); ++i) {
      Sample s = std::move(samples[i]);
      s.rgb.clear();
      s.boxes.clear();
      ReduceLabels(table, &s.labels);
      if (model) {
        tally("control").Add(s.labels.data(), predicted[i].data(), s.labels.size());
        tally(CameraPrefix(s.camera)).Add(s.labels.data(), predicted[i].data(), s.labels.size());
        s.labels = std::move(predicted[i]);
      }
      VABS_RETURN_IF_ERROR(writer.Add(std::move(s)));
      ++done;
    }
    context.Report({done, reader.num_samples(), 0.0, 0.0});
  }
  VABS_RETURN_IF_ERROR(writer.Finish());
  VABS_RETURN_IF_ERROR(WriteAbstractionJson(out_dir, info));
  auto* m = result.add_metrics();
  m->set_name("samples");
  m->set_value(static_cast<double>(done));
  AddFidelityMetrics(fidelity, classes, &result);
  result.set_ok(true);
  return result;
}

}  // namespace vabs::jobs
