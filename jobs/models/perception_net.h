// The perception network (docs/design.md): a small ResNet-style encoder (strides 2–16) with an
// FPN-like decoder, a per-pixel classifier at stride 2 upsampled to the image, and for Hybrid
// CenterNet heads (a heatmap per thing class, box size and centre offset) at stride 4, on an
// encoder of their own (config.detector_encoder; the paper's Hybrid is a segmentation model and
// a detection model) or on the segmentation's. Trained from scratch. Internal to jobs/ (includes
// torch).
#pragma once

#include <torch/torch.h>

#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <vector>

#include "jobs/dataset/shard.h"
#include "jobs/models/perception.h"
#include "jobs/models/perception_config.h"

namespace vabs::jobs {

inline constexpr int kDetectorStride = 4;

struct PerceptionNetOutput {
  torch::Tensor seg;     // [B, S+1, H, W] logits; channel S = outside the class set
  torch::Tensor heat;    // Hybrid: [B, 4, H/4, W/4] logits of the thing centres
  torch::Tensor size;    // Hybrid: [B, 2, H/4, W/4] box width, height in stride-4 cells
  torch::Tensor offset;  // Hybrid: [B, 2, H/4, W/4] centre offset within its cell
};

// The decoder's two outputs, which the heads read.
struct PerceptionFeatures {
  torch::Tensor f2;    // [B, D/2, H/2, W/2] the segmentation classifier's input
  torch::Tensor det4;  // Hybrid: [B, D, H/4, W/4] the detector heads' input
};

// The modules of one encoder and its decoder, registered on the module that owns them.
struct FpnParts {
  torch::nn::Sequential stem{nullptr};
  torch::nn::ModuleList stages{nullptr};   // strides 4, 8, 16
  torch::nn::ModuleList lateral{nullptr};  // 1×1 to the decoder width, strides 4, 8, 16
  torch::nn::Sequential smooth4{nullptr};
  // The stride-2 level (the segmentation's only): the stem's features plus the reduced
  // stride-4 map.
  torch::nn::Sequential lateral2{nullptr}, smooth2{nullptr};
  torch::nn::Conv2d reduce4{nullptr};
};

class PerceptionNetImpl : public torch::nn::Module {
 public:
  explicit PerceptionNetImpl(const PerceptionNetConfig& config);
  // x: [B, 3, H, W] float (see ImagesToInput), preferably channels-last. forward is Encode,
  // then Segment and (Hybrid) Detect; the trainer calls the parts to time them.
  PerceptionNetOutput forward(const torch::Tensor& x);
  PerceptionFeatures Encode(const torch::Tensor& x);
  // Seg logits at height × width, [B, S+1, H, W]: contiguous for a loss over the channels
  // (torch's log-softmax over channels-last channels is several times slower), channels-last
  // for an argmax (faster over the innermost dimension).
  torch::Tensor Segment(const PerceptionFeatures& features, int64_t height, int64_t width,
                        bool contiguous);
  // Fills out's heat, size and offset (Hybrid only).
  void Detect(const PerceptionFeatures& features, PerceptionNetOutput* out);
  double ForwardFlops() const { return flops_; }
  const PerceptionNetConfig& config() const { return config_; }
  // From now on the net runs with its BatchNorms folded into the convolutions before them and
  // every convolution through oneDNN (FoldedSequence, FoldedConv: jobs/models/basic_block.h),
  // in eval mode: a copy of the weights as they are now, for a net that no longer trains. The
  // same function up to rounding.
  void FoldForInference();

 private:
  // The Sequential's (or the convolution's) forward, or its folded copy after
  // FoldForInference.
  torch::Tensor Run(const torch::nn::Sequential& sequence, const torch::Tensor& x) const;
  torch::Tensor Run(const torch::nn::Conv2d& conv, const torch::Tensor& x) const;

  PerceptionNetConfig config_;
  FpnParts seg_;                                    // registered on this module: stem, stages, ...
  std::shared_ptr<torch::nn::Module> det_encoder_;  // "detector_encoder" (its own stem, ...)
  FpnParts det_;                                    // on det_encoder_, without the stride-2 level
  torch::nn::Conv2d classifier_{nullptr};
  torch::nn::Sequential det_head_{nullptr};
  // FoldForInference's copies of the Sequentials and convolutions, by module; null before.
  using Folded = std::function<torch::Tensor(const torch::Tensor&)>;
  std::shared_ptr<const std::map<const torch::nn::Module*, Folded>> folded_;
  double flops_ = 0;
};
TORCH_MODULE(PerceptionNet);

// Gives the 4-d weights channels-last strides (oneDNN's fast path with channels-last inputs).
void ToChannelsLast(torch::nn::Module& module);

// The PerceptionModel interface over a network (jobs/models/perception.cc): Predict and
// Abstract run it in eval mode without grad. Shares the weights with `net`.
std::unique_ptr<PerceptionModel> WrapPerceptionNet(PerceptionNet net);

// Images to the network's input: value/255 − 0.5, [B, 3, H, W] float with channels-last strides.
torch::Tensor ImagesToInput(const std::vector<const uint8_t*>& rgb, int width, int height);

// Per-pixel argmax of seg logits [B, S+1, H, W] → [B, H, W] uint8 with channel S mapped to
// kOutsideClassSet.
torch::Tensor SegToLabels(const torch::Tensor& seg_logits);

// CenterNet decoding of one image: 3×3 peaks of the heatmap scoring ≥ min_score, at most
// max_boxes, as boxes in image pixels.
std::vector<Detection> DecodeDetections(const PerceptionNetOutput& out, int64_t image,
                                        float min_score, int max_boxes, int width, int height);

// CenterNet training targets of a batch: the Gaussian-splatted heatmaps [B, 4, h, w], and at
// each box centre cell its size and offset with a mask [B, 1, h, w]. boxes[b]: the counted
// thing boxes of image b (SampleBox, sim class ids 2..5), already flipped if the image was.
struct DetectionTargets {
  torch::Tensor heat, size, offset, mask;
};
DetectionTargets MakeDetectionTargets(const std::vector<std::vector<SampleBox>>& boxes, int width,
                                      int height);

// Focal loss on the heatmap (CenterNet, α = 2, β = 4, normalised by the number of centres)
// + 0.1 · L1 on sizes + L1 on offsets at the centres.
torch::Tensor DetectionLoss(const PerceptionNetOutput& out, const DetectionTargets& t);

}  // namespace vabs::jobs
