// train_perception: the perception model of a Standard or Hybrid variant (docs/design.md), on
// the first `labelled_images` images of the perception set. Standard: fine masks of its K
// classes. Hybrid: coarse road / lane-marking polygons (simplified to label_error_px) and the
// boxes of vehicles, pedestrians and traffic lights. The mainline reads top to bottom: load the
// labelled images, render the held-out sets, train, measure, write perception.ckpt.
//
// Held-out metrics are measured on frames rendered here (jobs/perception_frames.h): Town02 in
// the test weathers and Town01 in the train weathers, on seeds of their own, never on
// training images. The same seed and thread count give the same weights.
#include <algorithm>
#include <chrono>
#include <map>
#include <cmath>
#include <nlohmann/json.hpp>

#include "jobs/dataset/annotation.h"
#include "jobs/dataset/coarse_labels.h"
#include "jobs/dataset/shard.h"
#include "jobs/kinds.h"
#include "jobs/models/checkpoint.h"
#include "jobs/models/perception_config.h"
#include "jobs/models/perception_metrics.h"
#include "jobs/models/perception_trainer.h"
#include "jobs/perception_frames.h"
#include "sim/classes.h"

namespace vabs::jobs {
namespace {

using Clock = std::chrono::steady_clock;

constexpr int kHeldOutFrames = 200;   // per held-out set
constexpr int kValidationFrames = 32;  // of the Town01 set, for the curve's val_loss
constexpr int kDefaultBatch = 16;
constexpr double kDefaultLearningRate = 2e-3;
constexpr int kMinEvalEvery = 25;  // iterations between two curve points; else 20 points
constexpr int kCurvePoints = 20;
constexpr int kReportEvery = 10;   // iterations between two progress reports

// What a variant learns from one labelled image.
PerceptionExample ExampleOf(const Sample& s, const PerceptionNetConfig& config,
                            int label_error_px) {
  PerceptionExample e;
  e.rgb = s.rgb;
  if (config.kind == "hybrid") {
    // Road polygons, lane-marking polygons on top: ids 0, 1 (SIX ids), else outside.
    e.seg = CoarseMask(s.labels.data(), config.width, config.height,
                       {static_cast<uint8_t>(sim::ClassId::kRoad),
                        static_cast<uint8_t>(sim::ClassId::kLaneMarking)},
                       std::max(0, label_error_px));
    for (const SampleBox& b : s.boxes) {
      if (b.class_id >= kFirstThingId && b.class_id < kFirstThingId + kDetectorClasses &&
          CountsAsTruth(b)) {
        e.boxes.push_back(b);
      }
    }
  } else {
    e.seg = s.labels;
    ReduceLabels(ClassReduction(config.classes), &e.seg);
  }
  return e;
}

void AddMetric(proto::JobResult* r, const std::string& name, double v) {
  if (std::isnan(v)) return;  // a class absent from the set has no IoU / AP
  auto* m = r->add_perception();
  m->set_name(name);
  m->set_value(v);
}

// What one group of held-out frames (all of a set, one weather, one camera) adds up to.
struct HeldOutTally {
  explicit HeldOutTally(int k) : abstraction(k), segmentation(2), dets(kDetectorClasses),
                                 truth(kDetectorClasses) {}
  ConfusionMatrix abstraction, segmentation;
  std::vector<std::vector<ScoredBox>> dets;
  std::vector<std::vector<TruthBox>> truth;
};

void AddTallyMetrics(const HeldOutTally& t, const PerceptionNetConfig& config,
                     const std::string& prefix, proto::JobResult* result) {
  const int k = config.num_classes();
  const auto names = ClassNames(config.classes);
  for (int c = 0; c < k; ++c) AddMetric(result, prefix + "/iou/" + names[c], t.abstraction.IoU(c));
  AddMetric(result, prefix + "/miou", t.abstraction.MeanIoU());
  // Road ∪ lane marking (the FIVE set has no lane marking: its road already is the union).
  AddMetric(result, prefix + "/iou/road_or_lane_marking",
            config.classes == proto::FIVE ? t.abstraction.IoU(0) : t.abstraction.IoUOf({0, 1}));
  if (!config.detector) return;
  AddMetric(result, prefix + "/seg_iou/road", t.segmentation.IoU(0));
  AddMetric(result, prefix + "/seg_iou/lane_marking", t.segmentation.IoU(1));
  double sum = 0;
  int n = 0;
  for (int c = 0; c < kDetectorClasses; ++c) {
    const double ap = AveragePrecision(t.dets[c], t.truth[c], 0.5);
    AddMetric(result, prefix + "/ap50/" + names[kFirstThingId + c], ap);
    if (!std::isnan(ap)) sum += ap, ++n;
  }
  if (n > 0) AddMetric(result, prefix + "/map50", sum / n);
}

const char* CameraName(CameraSlot c) {
  switch (c) {
    case CameraSlot::kLeft: return "left";
    case CameraSlot::kRight: return "right";
    default: return "centre";
  }
}

// IoU per class, mIoU and road ∪ lane marking of `model` on one held-out set; for Hybrid also
// its segmentation alone and the detector's AP at IoU 0.5 per thing class. Each figure is
// reported for the whole set (`set/...`), per weather (`set/weather10/...`) and per camera
// (`set/camera_left/...`): a pooled number can hide a weather or a view that fails.
Status MeasureHeldOut(PerceptionModel& model, const PerceptionNetConfig& config,
                      const std::string& set_name, const std::vector<Sample>& frames,
                      proto::JobResult* result) {
  const int k = config.num_classes();
  const auto table = ClassReduction(config.classes);
  const size_t px = static_cast<size_t>(config.width) * config.height;
  std::map<std::string, HeldOutTally> tallies;  // by metric prefix
  auto tally = [&](const std::string& prefix) -> HeldOutTally& {
    return tallies.try_emplace(prefix, k).first->second;
  };
  constexpr size_t kChunk = 32;
  for (size_t from = 0; from < frames.size(); from += kChunk) {
    std::vector<const uint8_t*> rgb;
    for (size_t i = from; i < std::min(frames.size(), from + kChunk); ++i) {
      rgb.push_back(frames[i].rgb.data());
    }
    std::vector<PerceptionPrediction> pred;
    VABS_RETURN_IF_ERROR(model.Predict(rgb, &pred));
    for (size_t j = 0; j < pred.size(); ++j) {
      const Sample& s = frames[from + j];
      HeldOutTally* groups[3] = {
          &tally(set_name), &tally(set_name + "/weather" + std::to_string(s.weather)),
          &tally(set_name + "/camera_" + CameraName(s.camera))};
      std::vector<uint8_t> gt = s.labels;
      ReduceLabels(table, &gt);
      for (HeldOutTally* t : groups) t->abstraction.Add(gt.data(), pred[j].labels.data(), px);
      if (!config.detector) continue;
      // The segmentation alone against the fine road / lane-marking masks.
      for (auto& v : gt) v = v <= 1 ? v : kOutsideClassSet;
      for (HeldOutTally* t : groups) t->segmentation.Add(gt.data(), pred[j].seg_labels.data(), px);
      const int image = static_cast<int>(from + j);
      for (const Detection& d : pred[j].detections) {
        for (HeldOutTally* t : groups) {
          t->dets[d.class_id - kFirstThingId].push_back({image, d.score, d.x0, d.y0, d.x1, d.y1});
        }
      }
      for (const SampleBox& b : s.boxes) {
        const int c = b.class_id - kFirstThingId;
        if (c < 0 || c >= kDetectorClasses) continue;
        for (HeldOutTally* t : groups) {
          t->truth[c].push_back({image, float(b.x0), float(b.y0), float(b.x1), float(b.y1),
                                 !CountsAsTruth(b)});
        }
      }
    }
  }
  for (const auto& [prefix, t] : tallies) AddTallyMetrics(t, config, prefix, result);
  return Status::Ok();
}

// The first `labelled` images of the perception set as what the variant learns from them.
// Every failure is deterministic; its message is the job's error.
Result<std::vector<PerceptionExample>> LabelledExamples(const DatasetReader& reader,
                                                        const PerceptionNetConfig& config,
                                                        int labelled, int label_error_px) {
  std::vector<PerceptionExample> examples;
  for (int shard = 0; shard < reader.num_shards() && static_cast<int>(examples.size()) < labelled;
       ++shard) {
    auto samples = reader.ReadShard(shard);
    if (!samples.ok()) return Status::Corruption(samples.status().ToString());
    for (const Sample& s : *samples) {
      if (static_cast<int>(examples.size()) == labelled) break;
      examples.push_back(ExampleOf(s, config, label_error_px));
    }
  }
  return examples;
}

using FrameSets = std::vector<std::pair<std::string, std::vector<Sample>>>;

// The held-out sets at the model's size, by name (Town01 in the train weathers last).
Result<FrameSets> RenderHeldOut(const DatasetFormat& format) {
  FrameSets held_out;
  for (const FrameSetSpec& set : HeldOutFrameSets(format.width, format.height, kHeldOutFrames)) {
    VABS_ASSIGN_OR_RETURN(auto frames, RenderExpertFrames(set));
    held_out.emplace_back(set.name, std::move(frames));
  }
  return held_out;
}

// Trains `trainer` for options.iterations, adding the curve to `result`. Cancelled when the
// job is; a diverged loss sets `diverged` to the job's error and stops.
Status TrainLoop(PerceptionTrainer& trainer, const PerceptionTrainOptions& options,
                 const std::vector<PerceptionExample>& validation, const JobContext& context,
                 proto::JobResult* result, std::string* diverged) {
  const int iterations = options.iterations;
  const int eval_every = std::max(kMinEvalEvery, iterations / kCurvePoints);
  const auto start = Clock::now();
  double loss_sum = 0;
  int loss_count = 0;
  for (int it = 0; it < iterations; ++it) {
    if (context.IsCancelled()) return Status::Cancelled("train_perception cancelled");
    const double loss = trainer.Step(it);
    if (!std::isfinite(loss)) {
      *diverged = "train_perception diverged: the loss is " + std::to_string(loss) +
                  " at iteration " + std::to_string(it) + " (lower perception.learning_rate)";
      return Status::Ok();
    }
    loss_sum += loss;
    ++loss_count;
    const bool last = it + 1 == iterations;
    if ((it + 1) % eval_every == 0 || last) {
      auto* pt = result->add_curve();
      pt->set_step(it + 1);
      pt->set_loss(loss_sum / loss_count);
      pt->set_val_loss(trainer.Loss(validation));
      pt->set_learning_rate(trainer.LearningRate(it));
      loss_sum = 0;
      loss_count = 0;
    }
    if ((it + 1) % kReportEvery == 0 || last) {
      const double elapsed = std::chrono::duration<double>(Clock::now() - start).count();
      context.Report({it + 1, iterations, loss, elapsed / (it + 1) * (iterations - it - 1),
                      double(options.batch) * (it + 1) / std::max(elapsed, 1e-9)});
    }
  }
  return Status::Ok();
}

}  // namespace

Result<proto::JobResult> RunTrainPerception(const proto::JobSpec& spec, const JobContext& context) {
  proto::JobResult result = StartResult(spec);
  const auto& p = spec.train_perception();
  const auto& v = p.variant();
  if (!v.has_standard() && !v.has_hybrid()) {
    return Deterministic(result, "train_perception: variant " + v.name() +
                                     " is neither standard nor hybrid: it has no perception model");
  }
  const bool hybrid = v.has_hybrid();
  const int labelled = hybrid ? v.hybrid().labelled_images() : v.standard().labelled_images();
  const int label_error_px = hybrid ? v.hybrid().label_error_px() : 0;
  const proto::ClassSet classes = hybrid ? proto::SIX : v.standard().classes();
  PerceptionTrainOptions options;
  options.seed = spec.seed();
  options.iterations = p.perception().iterations();
  options.batch = p.perception().batch() > 0 ? p.perception().batch() : kDefaultBatch;
  options.learning_rate =
      p.perception().learning_rate() > 0 ? p.perception().learning_rate() : kDefaultLearningRate;
  if (labelled <= 0 || options.iterations <= 0 || ClassCount(classes) == 0) {
    return Deterministic(result, "train_perception: variant " + v.name() +
                                     " needs labelled_images > 0, a class set and "
                                     "perception.iterations > 0");
  }
  SetComputeThreads(context.threads);

  // The labelled images: the first `labelled` of the perception set.
  VABS_ASSIGN_OR_RETURN(const std::string input_dir,
                        InputWithFile(spec, context, "perception/index.json"));
  auto reader_or = DatasetReader::Open(input_dir + "/perception");
  if (!reader_or.ok()) return Deterministic(result, reader_or.status().ToString());
  const DatasetReader& reader = *reader_or;
  const DatasetFormat& format = reader.format();
  if (!format.has_rgb || !format.has_labels || format.labels_kind != "gt14") {
    return Deterministic(result, reader.dir() + ": a perception set needs RGB and 14-class labels");
  }
  if (reader.num_samples() < labelled) {
    return Deterministic(result, reader.dir() + " holds " + std::to_string(reader.num_samples()) +
                                     " images, fewer than the " + std::to_string(labelled) +
                                     " labelled images of variant " + v.name() +
                                     " (raise collect.perception_images)");
  }
  PerceptionNetConfig config =
      DefaultPerceptionConfig(hybrid ? "hybrid" : "standard", classes, format.width, format.height);
  auto examples = LabelledExamples(reader, config, labelled, label_error_px);
  if (!examples.ok()) return Deterministic(result, examples.status().message());

  // The held-out sets, and a few Town01 frames for the curve's validation loss.
  VABS_ASSIGN_OR_RETURN(const FrameSets held_out, RenderHeldOut(format));
  std::vector<PerceptionExample> validation;
  for (const Sample& s : held_out.back().second) {
    if (static_cast<int>(validation.size()) == kValidationFrames) break;
    validation.push_back(ExampleOf(s, config, label_error_px));
  }

  auto trainer_or = PerceptionTrainer::Create(config, options, std::move(*examples));
  if (!trainer_or.ok()) return Deterministic(result, trainer_or.status().ToString());
  PerceptionTrainer& trainer = **trainer_or;

  const int iterations = options.iterations;
  const auto start = Clock::now();
  std::string diverged;
  VABS_RETURN_IF_ERROR(TrainLoop(trainer, options, validation, context, &result, &diverged));
  if (!diverged.empty()) return Deterministic(result, diverged);
  const double train_s = std::chrono::duration<double>(Clock::now() - start).count();

  for (const auto& [name, frames] : held_out) {
    VABS_RETURN_IF_ERROR(MeasureHeldOut(trainer.model(), config, name, frames, &result));
  }

  config.training = {{"seed", options.seed},
                     {"training_seed", p.training_seed()},
                     {"iterations", iterations},
                     {"batch", options.batch},
                     {"micro_batch", options.micro_batch},
                     {"learning_rate", options.learning_rate},
                     {"labelled_images", labelled},
                     {"label_error_px", label_error_px},
                     {"threads", context.threads},
                     {"train_s", train_s}};
  VABS_RETURN_IF_ERROR(WriteCheckpoint(context.output_dir + "/perception.ckpt",
                                       {kPerceptionModelKind, PerceptionConfigJson(config),
                                        trainer.WeightsBytes()}));
  auto metric = [&](const char* n, double value) {
    auto* m = result.add_metrics();
    m->set_name(n);
    m->set_value(value);
  };
  metric("train_loss", result.curve(result.curve_size() - 1).loss());
  metric("val_loss", result.curve(result.curve_size() - 1).val_loss());
  metric("train_s", train_s);
  metric("images_per_s", double(iterations) * options.batch / std::max(1e-9, train_s));
  metric("gflop_per_image_forward", trainer.ForwardFlops() / 1e9);
  result.set_ok(true);
  return result;
}

}  // namespace vabs::jobs
