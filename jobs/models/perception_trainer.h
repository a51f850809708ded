// Training a perception network (Standard segmentation, Hybrid segmentation + detector) behind a
// torch-free interface, shared by the train_perception job, `vabs bench perception` and the
// tests. Deterministic: the seed fixes the initialisation, and the minibatch of iteration i
// and its augmentation come from DeriveSeed(seed, i), so the same seed and thread count give
// the same weights, whatever ran before.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "jobs/dataset/shard.h"
#include "jobs/models/perception.h"
#include "jobs/models/perception_config.h"
#include "shared/status.h"

namespace vabs::jobs {

// One labelled training image.
struct PerceptionExample {
  std::vector<uint8_t> rgb;      // [H][W][3]
  std::vector<uint8_t> seg;      // [H][W] segmentation target: 0..S-1, or kOutsideClassSet
  std::vector<SampleBox> boxes;  // Hybrid: the counted thing boxes (sim ids 2..5)
};

struct PerceptionTrainOptions {
  uint64_t seed = 1;
  int iterations = 1000;
  int batch = 16;
  // A batch goes through in micro-batches with gradient accumulation (cache-bound otherwise,
  // docs/design.md); BatchNorm statistics come from the micro-batch.
  int micro_batch = 8;
  double learning_rate = 2e-3;  // Adam; linear warm-up, then cosine decay to 5 %
  bool augment = true;          // horizontal flips and colour jitter (the test weathers differ)
};

// Wall seconds of each phase of the training steps it is passed to, summed over them.
struct PerceptionStepPhases {
  double augment_s = 0;    // photometric augmentation and flips of the images
  double assemble_s = 0;   // label maps, box lists, the input tensor
  double targets_s = 0;    // Hybrid: the CenterNet targets
  double encode_s = 0;     // forward: encoder and decoder
  double segment_s = 0;    // forward: classifier and upsampling to the image
  double detect_s = 0;     // forward: Hybrid's detector heads
  double seg_loss_s = 0;   // cross entropy
  double det_loss_s = 0;   // Hybrid: focal and box losses
  double backward_s = 0;   // the whole backward pass
  double optimizer_s = 0;  // zero_grad and Adam's step
  double Total() const {
    return augment_s + assemble_s + targets_s + encode_s + segment_s + detect_s + seg_loss_s +
           det_loss_s + backward_s + optimizer_s;
  }
};

class PerceptionTrainer {
 public:
  ~PerceptionTrainer();
  // InvalidArgument on a bad config or options, or examples of the wrong size.
  static Result<std::unique_ptr<PerceptionTrainer>> Create(const PerceptionNetConfig& config,
                                                           const PerceptionTrainOptions& options,
                                                           std::vector<PerceptionExample> data);

  // One optimiser step of iteration `iteration`. Returns the batch's loss; a non-finite loss is
  // returned as is (the weights are then not updated) for the caller to fail on.
  // `phases`, when given, gains the step's time per phase.
  double Step(int64_t iteration, PerceptionStepPhases* phases = nullptr);
  double LearningRate(int64_t iteration) const;
  // Mean loss over `examples` without augmentation (eval mode, no grad).
  double Loss(const std::vector<PerceptionExample>& examples);
  // The network as trained so far, sharing its weights; valid while the trainer lives. Using
  // it switches the network to eval mode until the next Step.
  PerceptionModel& model();
  // The model file's payload (weights; no optimiser state).
  std::string WeightsBytes();
  double ForwardFlops() const;
  const PerceptionNetConfig& config() const;
  int64_t num_examples() const;

 private:
  struct State;
  explicit PerceptionTrainer(std::unique_ptr<State> state);
  std::unique_ptr<State> s_;
};

}  // namespace vabs::jobs
