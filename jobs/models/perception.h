// The perception front end of the Standard and Hybrid abstractions (docs/design.md), behind a
// torch-free interface: the abstract and evaluate jobs and the tools call it without seeing
// the network. A model maps camera images to label maps in its variant's reduced class set
// (jobs/dataset/annotation.h): Standard predicts its K classes per pixel; Hybrid segments road
// and lane marking and paints its detector's boxes on top (pedestrian highest), giving ids of
// the SIX set.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "shared/status.h"

namespace vabs::jobs {

// One box of the Hybrid detector, in pixels of the model's image (half-open bounds).
struct Detection {
  uint8_t class_id = 0;  // SIX id: 2 vehicle, 3 pedestrian, 4 green light, 5 red light
  float score = 0;       // heatmap peak in [0, 1]
  float x0 = 0, y0 = 0, x1 = 0, y1 = 0;
};

// Everything a model predicts for one image.
struct PerceptionPrediction {
  std::vector<uint8_t> labels;      // [H][W] the abstraction (what Abstract returns)
  std::vector<uint8_t> seg_labels;  // [H][W] Hybrid: the segmentation alone (road, lane
                                    // marking, else kOutsideClassSet); Standard: empty
  std::vector<Detection> detections;  // Hybrid: every peak scoring ≥ 0.05 (for AP); painted
                                      // are those ≥ paint_threshold()
};

class PerceptionModel {
 public:
  virtual ~PerceptionModel() = default;

  // Loads a model file written by train_perception (`<store>/<key>/perception.ckpt`).
  // NotFound if missing; Corruption naming the path on a bad magic, version, checksum or
  // contents.
  static Result<std::unique_ptr<PerceptionModel>> Load(const std::string& path);
  // Load for driving (evaluate, vabs drive): the BatchNorms folded into the convolutions
  // (PerceptionNetImpl::FoldForInference), about a tenth faster. The same function up to
  // rounding, which may move a pixel's label: the abstraction a policy trains on (abstract)
  // keeps Load's exact output.
  static Result<std::unique_ptr<PerceptionModel>> LoadForDriving(const std::string& path);

  virtual int num_classes() const = 0;  // K: ids 0..K-1 in the output
  virtual int width() const = 0;        // the image size it was trained at
  virtual int height() const = 0;
  virtual std::string kind() const = 0;  // "standard" | "hybrid"
  // The forward pass's FLOPs (multiply-adds × 2) per image, counted from the layers.
  virtual double ForwardFlops() const = 0;

  // rgb: n images, each [H][W][3] RGB uint8 at width() × height(). out: n label maps
  // [H][W] with ids 0..K-1 (or kOutsideClassSet where nothing is predicted). Runs as one batch
  // (callers chunk). Uses the calling thread's torch thread setting.
  virtual Status Abstract(const std::vector<const uint8_t*>& rgb,
                          std::vector<std::vector<uint8_t>>* out) = 0;

  // As Abstract, with the Hybrid's segmentation and detections beside the abstraction.
  virtual Status Predict(const std::vector<const uint8_t*>& rgb,
                         std::vector<PerceptionPrediction>* out) = 0;
};

}  // namespace vabs::jobs
