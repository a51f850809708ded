// The perception front end of the Standard and Hybrid abstractions (DESIGN §4), behind a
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

class PerceptionModel {
 public:
  virtual ~PerceptionModel() = default;

  // Loads a model file written by train_perception (`<store>/<key>/perception.ckpt`).
  // NotFound if missing; Corruption naming the path on a bad magic, version, checksum or
  // contents.
  static Result<std::unique_ptr<PerceptionModel>> Load(const std::string& path);

  virtual int num_classes() const = 0;  // K: ids 0..K-1 in the output
  virtual int width() const = 0;        // the image size it was trained at
  virtual int height() const = 0;

  // rgb: n images, each [H][W][3] RGB uint8 at width() × height(). out: n label maps
  // [H][W] with ids 0..K-1 (or kOutsideClassSet where nothing is predicted). Runs as one batch
  // (callers chunk). Uses the calling thread's torch thread setting.
  virtual Status Abstract(const std::vector<const uint8_t*>& rgb,
                          std::vector<std::vector<uint8_t>>* out) = 0;
};

}  // namespace vabs::jobs
