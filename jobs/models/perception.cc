// PerceptionModel over the torch network: loading the model file and batched inference.
#include "jobs/models/perception.h"

#include <algorithm>

#include "jobs/dataset/annotation.h"
#include "jobs/models/checkpoint.h"
#include "jobs/models/perception_metrics.h"
#include "jobs/models/perception_net.h"
#include "jobs/models/torch_util.h"

namespace vabs::jobs {
namespace {

// Peaks below this are not worth returning, even for the AP's precision–recall sweep.
constexpr float kMinDetectionScore = 0.05f;
constexpr int kMaxDetections = 64;
constexpr size_t kInferenceChunk = 8;

class TorchPerceptionModel : public PerceptionModel {
 public:
  explicit TorchPerceptionModel(PerceptionNet net) : net_(std::move(net)) {}

  int num_classes() const override { return net_->config().num_classes(); }
  int width() const override { return net_->config().width; }
  int height() const override { return net_->config().height; }
  std::string kind() const override { return net_->config().kind; }
  double ForwardFlops() const override { return net_->ForwardFlops(); }

  Status Abstract(const std::vector<const uint8_t*>& rgb,
                  std::vector<std::vector<uint8_t>>* out) override {
    std::vector<PerceptionPrediction> predictions;
    VABS_RETURN_IF_ERROR(Predict(rgb, &predictions));
    out->clear();
    for (auto& p : predictions) out->push_back(std::move(p.labels));
    return Status::Ok();
  }

  Status Predict(const std::vector<const uint8_t*>& rgb,
                 std::vector<PerceptionPrediction>* out) override {
    out->clear();
    if (rgb.empty()) return Status::Ok();
    const PerceptionNetConfig& c = net_->config();
    const size_t px = static_cast<size_t>(c.width) * c.height;
    try {
      c10::InferenceMode inference;
      net_->eval();
      out->resize(rgb.size());
      // The batch goes through in chunks: a whole batch of 64 at 200×88 is cache-bound and
      // ran 3× slower per image than one image at a time (`vabs bench perception`).
      for (size_t from = 0; from < rgb.size(); from += kInferenceChunk) {
        const std::vector<const uint8_t*> chunk(
            rgb.begin() + from, rgb.begin() + std::min(rgb.size(), from + kInferenceChunk));
        const auto output = net_->forward(ImagesToInput(chunk, c.width, c.height));
        const auto labels = SegToLabels(output.seg);  // [b, H, W] uint8
        const uint8_t* lp = labels.data_ptr<uint8_t>();
        for (size_t i = 0; i < chunk.size(); ++i) {
          PerceptionPrediction& p = (*out)[from + i];
          p.labels.assign(lp + i * px, lp + (i + 1) * px);
          if (!c.detector) continue;
          p.seg_labels = p.labels;  // road 0, lane marking 1: already SIX ids
          p.detections = DecodeDetections(output, static_cast<int64_t>(i), kMinDetectionScore,
                                          kMaxDetections, c.width, c.height);
          PaintDetections(p.detections, c.paint_threshold, c.width, c.height, p.labels.data());
        }
      }
    } catch (const std::exception& e) {
      return Status::Internal(std::string("perception forward pass failed: ") + e.what());
    }
    return Status::Ok();
  }

 private:
  PerceptionNet net_;
};

}  // namespace

std::unique_ptr<PerceptionModel> WrapPerceptionNet(PerceptionNet net) {
  return std::make_unique<TorchPerceptionModel>(std::move(net));
}

namespace {

Result<PerceptionNet> LoadNet(const std::string& path) {
  VABS_ASSIGN_OR_RETURN(const CheckpointFile file, ReadCheckpoint(path, kPerceptionModelKind));
  VABS_ASSIGN_OR_RETURN(const PerceptionNetConfig config,
                        ParsePerceptionConfig(file.config_json, path));
  PerceptionNet net(config);
  VABS_RETURN_IF_ERROR(LoadModuleBytes(file.payload, path, *net));
  ToChannelsLast(*net);
  net->eval();
  return net;
}

}  // namespace

Result<std::unique_ptr<PerceptionModel>> PerceptionModel::Load(const std::string& path) {
  VABS_ASSIGN_OR_RETURN(PerceptionNet net, LoadNet(path));
  return WrapPerceptionNet(std::move(net));
}

Result<std::unique_ptr<PerceptionModel>> PerceptionModel::LoadForDriving(const std::string& path) {
  VABS_ASSIGN_OR_RETURN(PerceptionNet net, LoadNet(path));
  net->FoldForInference();
  return WrapPerceptionNet(std::move(net));
}

}  // namespace vabs::jobs
