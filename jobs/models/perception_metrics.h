// What a perception model is judged by (held-out IoU and box AP) and the Hybrid's painting of
// boxes over its segmentation. Torch-free, plain loops: the reference the tests check.
#pragma once

#include <cstdint>
#include <vector>

#include "jobs/dataset/shard.h"
#include "jobs/models/perception.h"

namespace vabs::jobs {

// Pixel confusion over K classes plus one "outside the class set" bucket (id ≥ K, e.g.
// kOutsideClassSet).
class ConfusionMatrix {
 public:
  explicit ConfusionMatrix(int k);
  // truth, pred: n reduced ids each.
  void Add(const uint8_t* truth, const uint8_t* pred, size_t n);
  // TP / (TP + FP + FN) of class c, or NaN when c never occurs in truth or prediction.
  double IoU(int c) const;
  // IoU of the union of classes (e.g. road ∪ lane marking counted as one class).
  double IoUOf(const std::vector<int>& classes) const;
  // Mean IoU over the classes 0..K-1 that occur (NaN ones skipped).
  double MeanIoU() const;
  int k() const { return k_; }

 private:
  int k_;
  std::vector<int64_t> m_;  // [(K+1) × (K+1)] truth-major
};

// Paints detections scoring ≥ threshold as filled boxes into `labels` ([H][W] SIX ids), in the
// fixed priority green light < red light < vehicle < pedestrian (later paints over earlier).
void PaintDetections(const std::vector<Detection>& detections, float threshold, int width,
                     int height, uint8_t* labels);

// Whether a ground-truth box is big and visible enough to be detected and scored (at least
// 3×3 px and a quarter visible); smaller ones are ignored, neither matched nor missed.
bool CountsAsTruth(const SampleBox& b);

// Box IoU of half-open boxes.
double BoxIoU(float ax0, float ay0, float ax1, float ay1, float bx0, float by0, float bx1,
              float by1);

// Detections and truth of one class over a set of images.
struct ScoredBox {
  int image = 0;
  float score = 0;
  float x0 = 0, y0 = 0, x1 = 0, y1 = 0;
};
struct TruthBox {
  int image = 0;
  float x0 = 0, y0 = 0, x1 = 0, y1 = 0;
  bool ignore = false;  // matched detections are dropped, unmatched truth is not a miss
};
// Average precision at `iou_threshold` (greedy matching in score order, each truth once;
// all-point interpolated area under precision–recall, as PASCAL VOC 2010+). NaN when no
// counted truth box exists.
double AveragePrecision(std::vector<ScoredBox> detections, const std::vector<TruthBox>& truth,
                        double iou_threshold);

}  // namespace vabs::jobs
